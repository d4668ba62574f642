"""sweep --shard I/N and landscape merge: the merged shards are the single-machine landscape,
and anything but the complete, distinct shards of one sweep is refused in one line."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from evo.landscape import records
from evo.landscape.shards import ShardError, merge_shards
from evo.landscape.sweep import select_ids
from test_sweep import assert_same_rows, quiet_run, toy_config

ROOT = Path(__file__).resolve().parents[1]
WHOLE = dict(batch_size=5, chunk_size=5, limit=None, sample=40, seed=3)


def _shards(tmp_path, count, **overrides):
    dirs = []
    for i in range(count):
        quiet_run(toy_config(**{**WHOLE, **overrides}, shard=(i, count)), tmp_path / f"shard-{i}")
        dirs.append(tmp_path / f"shard-{i}")
    return dirs


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "landscape"
    quiet_run(toy_config(**WHOLE), out)
    return out


def test_shards_are_the_blocks_of_the_selection():
    ids = select_ids(toy_config(**WHOLE))
    blocks = [select_ids(toy_config(**WHOLE, shard=(i, 3))) for i in range(3)]
    assert [len(b) for b in blocks] == [14, 13, 13]
    assert sorted(int(i) for b in blocks for i in b) == ids.tolist()


def test_merged_shards_equal_the_single_machine_landscape_file_for_file(whole, tmp_path):
    dirs = _shards(tmp_path, 3, batch_size=3, chunk_size=4)  # layouts never change a row
    assert merge_shards(dirs[::-1], tmp_path / "merged", log=lambda _: None) == 40
    assert_same_rows(records.load_landscape(tmp_path / "merged", with_weights=True),
                     records.load_landscape(whole, with_weights=True))
    # chunked as the whole sweep (batches a multiple of chunks): the same files, byte for byte
    again = _shards(tmp_path / "b", 3)
    merge_shards(again, tmp_path / "merged-b", log=lambda _: None)
    for name in sorted(p.name for p in whole.glob("part-*")) + [records.MANIFEST]:
        assert (tmp_path / "merged-b" / name).read_bytes() == (whole / name).read_bytes(), name
    # and the whole sweep's command finds nothing to do on it
    summary, lines = quiet_run(toy_config(**WHOLE), tmp_path / "merged")
    assert summary.n_run == 0 and "nothing to do" in lines[0]


def test_anything_but_the_complete_distinct_shards_of_one_sweep_is_refused(whole, tmp_path):
    dirs = _shards(tmp_path, 3)
    other = _shards(tmp_path / "other", 3, generations=3)
    unfinished = tmp_path / "unfinished"
    shutil.copytree(dirs[2], unfinished)
    next(unfinished.glob("part-*")).unlink()
    for given, message in [
        (dirs[:2], r"shard\(s\) 2/3 missing"),
        ([*dirs, dirs[1]], "shard 1/3 given twice"),
        ([dirs[0], dirs[1], other[2]], "a shard of another sweep than .*generations: stored 3, requested 4"),
        ([dirs[0], dirs[1], unfinished], "the shard is unfinished"),
        ([whole, *dirs[1:]], "a whole sweep, not a shard"),
        ([tmp_path / "nothing", *dirs[1:]], "not a sweep directory"),
    ]:
        with pytest.raises(ShardError, match=message):
            merge_shards(given, tmp_path / "out", log=lambda _: None)
        assert not (tmp_path / "out").exists()
    with pytest.raises(ShardError, match="already holds a landscape"):
        merge_shards(dirs, whole, log=lambda _: None)


def test_cli_shard_and_merge(tmp_path):
    def cli(*args):
        return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True,
                              text=True, cwd=tmp_path, timeout=600)
    bad = cli("sweep", "--grid", "2x2", "--shard", "3/3", "--out", "x")
    assert bad.returncode == 2 and "0 <= I < N" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    bad = cli("sweep", "--grid", "2x2", "--shard", "two", "--out", "x")
    assert bad.returncode == 2 and "--shard must be I/N" in bad.stderr
    common = ["--grid", "2x2", "--generations", "1", "--pop", "2", "--limit", "6"]
    for i in range(2):
        done = cli("sweep", *common, "--shard", f"{i}/2", "--out", f"s{i}")
        assert done.returncode == 0, done.stderr
        assert json.loads((tmp_path / f"s{i}" / "manifest.json").read_text())["config"]["shard"] == [i, 2]
    merged = cli("landscape", "merge", "s0", "s1", "--out", "m")
    assert merged.returncode == 0 and "merged 2 shards" in merged.stderr, merged.stderr
    whole = cli("sweep", *common, "--out", "m")
    assert whole.returncode == 0 and "nothing to do" in whole.stderr, whole.stderr
    refused = cli("landscape", "merge", "s0", "--out", "m2")
    assert refused.returncode == 2 and "shard(s) 1/2 missing" in refused.stderr
