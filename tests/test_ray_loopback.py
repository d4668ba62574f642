"""Ray on loopback only: while a sweep runs on the local Ray executor, and while a multi-node
cluster on this machine serves a driver, every TCP socket of every Ray process (and of the
driver) has a loopback local and peer address; no listener on the wildcard address."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.loopback_cluster import LoopbackCluster, off_loopback, short_ray_dir, tcp_sockets
from evo.ray_loopback import is_loopback_address, is_loopback_ip

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ["sweep", "--grid", "2x2", "--generations", "2", "--pop", "4", "--limit", "4",
         "--batch-size", "2", "--chunk-size", "2", "--seed", "1", "--executor", "ray"]


@pytest.mark.parametrize("address, loopback", [
    ("127.0.0.1:6379", True), ("localhost:6379", True), ("127.0.0.2:6379", True),
    ("[::1]:6379", True), ("10.0.0.5:6379", False), ("head-node:6379", False),
    ("ray://127.0.0.1:10001", False), ("auto", False), (None, False)])
def test_loopback_addresses_are_told_from_others(address, loopback):
    assert is_loopback_address(address) is loopback


@pytest.mark.parametrize("ip, loopback", [
    ("127.0.0.1", True), ("::ffff:127.0.0.1", True), ("::1", True), ("0.0.0.0", False),
    ("::", False), ("192.0.2.2", False), ("::ffff:192.0.2.2", False)])
def test_socket_addresses_are_told_from_others(ip, loopback):
    assert is_loopback_ip(ip) is loopback


def test_inside_loopback_only_http_to_anything_but_loopback_goes_to_a_closed_loopback_port(monkeypatch):
    """What keeps Ray's dashboard from asking the cloud metadata services (see evo.ray_loopback):
    the proxy `requests` picks for their URLs is on loopback, none for loopback URLs, and the
    environment is the user's again afterwards."""
    import requests

    from evo.ray_loopback import CLOSED_PROXY, loopback_only
    monkeypatch.setenv("https_proxy", "http://proxy.example:3128")
    monkeypatch.delenv("http_proxy", raising=False)
    with loopback_only():
        for url in ("http://169.254.169.254/latest/meta-data/", "http://metadata.google.internal/v1"):
            assert requests.utils.get_environ_proxies(url)["http"] == CLOSED_PROXY
        assert is_loopback_address(CLOSED_PROXY.split("//")[1])
        assert "http" not in requests.utils.get_environ_proxies("http://127.0.0.1:8265/api")
    assert os.environ["https_proxy"] == "http://proxy.example:3128" and "http_proxy" not in os.environ


def _watch(command, env, roots=()) -> tuple[set, str]:
    """Runs cli.py with ``command``, collecting the TCP sockets of it, its descendants and the
    processes ``roots`` every 0.2 s until it ends. Returns (sockets, stderr)."""
    log = Path(env["RAY_TMPDIR"]) / "driver.log"
    with open(log, "w") as err:
        driver = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), *command], cwd=ROOT,
                                  env=env, stdout=subprocess.DEVNULL, stderr=err)
        seen = set()
        while driver.poll() is None:
            seen |= tcp_sockets([driver.pid, *roots])
            time.sleep(0.2)
    text = log.read_text()
    assert driver.returncode == 0, text[-3000:]
    return seen, text


def _assert_ray_on_loopback(sockets):
    names = {name for name, status, _, _ in sockets if status == "LISTEN"}
    assert {"gcs_server", "raylet"} <= names, sorted(sockets)    # Ray's servers were watched
    assert off_loopback(sockets) == []


@pytest.fixture
def ray_dir():
    path = short_ray_dir()
    yield path
    shutil.rmtree(path, ignore_errors=True)


def test_a_sweep_on_the_local_ray_executor_listens_and_talks_on_loopback_only(tmp_path, ray_dir):
    env = {**os.environ, "RAY_TMPDIR": str(ray_dir), "RAY_USAGE_STATS_ENABLED": "0"}
    env.pop("RAY_ADDRESS", None)
    # the address `ray start` leaves for later drivers, of a cluster long gone (or of another
    # one on the network): the local executor starts its own instance all the same
    (ray_dir / "ray").mkdir()
    (ray_dir / "ray" / "ray_current_cluster").write_text("192.0.2.1:6379")
    sockets, _ = _watch([*SWEEP, "--out", str(tmp_path / "landscape")], env)
    _assert_ray_on_loopback(sockets)
    assert len(list((tmp_path / "landscape").glob("part-*.parquet"))) == 2


def test_a_multi_node_cluster_and_its_driver_stay_on_loopback(tmp_path):
    with LoopbackCluster() as cluster:
        cluster.start(workers=2)
        assert cluster.address.startswith("127.0.0.1:")
        # the driver finds the cluster by Ray's RAY_ADDRESS (benchmarks/ray_faults.py gives
        # --address): joined on loopback all the same
        sockets, text = _watch([*SWEEP, "--out", str(tmp_path / "landscape")],
                               {**cluster.env, "RAY_ADDRESS": cluster.address},
                               roots=[cluster.host.pid])
        _assert_ray_on_loopback(sockets)
        raylets = {s[2] for s in sockets if s[0] == "raylet" and s[1] == "LISTEN"}
        assert len(raylets) >= 3 * 2    # head and two worker nodes, each with two servers
    assert f"Connecting to existing Ray cluster at address: {cluster.address}" in text
    assert len(list((tmp_path / "landscape").glob("part-*.parquet"))) == 2
