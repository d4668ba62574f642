"""A real SLURM run: a one-node cluster on this machine (studies/slurm/local-cluster.sh), a
sweep submitted as an array of shards with the merge step after it (studies/slurm/submit.sh),
and the merged landscape compared row for row with the same sweep run here."""

import os
import shutil
import socket
import sys
import subprocess
import time
from pathlib import Path

import pytest

from evo.landscape import records
from evo.landscape.sweep import SweepConfig, run_sweep
from test_sweep import assert_same_rows

ROOT = Path(__file__).resolve().parents[1]
SLURM = ROOT / "studies" / "slurm"
OPTIONS = "--grid 2x2 --generations 2 --pop 2 --limit 7 --seed 5"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("", 0))
        return s.getsockname()[1]


@pytest.fixture
def cluster(tmp_path):
    if shutil.which("slurmctld") is None or os.geteuid() != 0:
        if os.environ.get("CI"):
            pytest.fail("CI needs Debian's slurm-wlm and root for the SLURM test (.ci/run installs it)")
        pytest.skip("needs Debian's slurm-wlm (apt-get install slurm-wlm) and root")
    env = {**os.environ, "SLURMCTLD_PORT": str(_free_port()), "SLURMD_PORT": str(_free_port())}
    started = subprocess.run([str(SLURM / "local-cluster.sh"), "start", str(tmp_path / "slurm")],
                             env=env, capture_output=True, text=True, timeout=120)
    assert started.returncode == 0, started.stderr + started.stdout
    try:
        yield {**os.environ, "SLURM_CONF": str(tmp_path / "slurm" / "slurm.conf"),
               "PY": sys.executable}
    finally:
        subprocess.run([str(SLURM / "local-cluster.sh"), "stop", str(tmp_path / "slurm")])


def test_a_sweep_as_a_slurm_array_merges_into_the_single_machine_landscape(cluster, tmp_path):
    out = tmp_path / "run"
    submitted = subprocess.run([str(SLURM / "submit.sh"), "3", str(out), OPTIONS], env=cluster,
                               cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert submitted.returncode == 0, submitted.stderr
    array, merge = submitted.stdout.split()
    deadline = time.time() + 600
    while time.time() < deadline:
        queued = subprocess.run(["squeue", "-h", "-j", f"{array},{merge}"], env=cluster,
                                capture_output=True, text=True).stdout
        if not queued.strip():
            break
        time.sleep(2)
    logs = {p.name: p.read_text() for p in (out / "logs").glob("*.out")}
    assert (out / "landscape" / records.MANIFEST).exists(), logs
    assert "merged 3 shards" in logs["merge.out"], logs
    config = SweepConfig(grid="2x2", generations=2, pop_size=2, limit=7, seed=5)
    run_sweep(config, tmp_path / "here", progress=False, log=lambda _: None, episodes_per_s=1.0)
    assert_same_rows(records.load_landscape(out / "landscape"), records.load_landscape(tmp_path / "here"))
