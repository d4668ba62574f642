"""The committed reproduction studies (studies/GRID/) rerun: `analyze all` on their committed
records gives exactly the committed analysis numbers (docs/reproduction.md quotes them)."""

import json
from pathlib import Path

import pytest

from analysis import report

ROOT = Path(__file__).resolve().parents[1]
ANALYSED = sorted(p.parents[1] for p in (ROOT / "studies").glob("*/analysis/report.json"))


def inputs(study: Path) -> tuple[Path, list[Path]]:
    """The landscape and the co-optimization records the committed analysis was computed from,
    in its order (``report.json`` names them relative to the repository root)."""
    named = json.loads((study / "analysis" / "report.json").read_text())["inputs"]
    return ROOT / named["landscape"], [ROOT / d for d in named["runs"]]


@pytest.mark.skipif(not ANALYSED, reason="no analysed study is committed")
@pytest.mark.parametrize("study", ANALYSED, ids=[p.name for p in ANALYSED])
def test_analyze_all_reproduces_the_committed_numbers(study, tmp_path):
    landscape, runs = inputs(study)
    results, skipped, _ = report.analyze("all", landscape, runs, tmp_path,
                                         cache_dir=tmp_path / "cache")
    assert not skipped, skipped
    for result in results:
        name = f"{result.name}.json"
        committed = json.loads((study / "analysis" / name).read_text())
        assert json.loads((tmp_path / name).read_text()) == committed, name
