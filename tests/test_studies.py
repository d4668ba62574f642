"""The committed reproduction studies (studies/GRID/) rerun: `analyze all` on their committed
records gives exactly the committed analysis numbers (docs/reproduction.md quotes them)."""

import json
from pathlib import Path

import pytest

from analysis import report

STUDIES = Path(__file__).resolve().parents[1] / "studies"
ANALYSED = sorted(p.parents[1] for p in STUDIES.glob("*/analysis/report.html"))


def record_dirs(study: Path) -> list[Path]:
    """The study's co-optimization records in the order studies/study.sh gives them."""
    return sorted(study.glob("coopt-*")) + sorted(study.glob("control-only-*"))


@pytest.mark.skipif(not ANALYSED, reason="no analysed study is committed")
@pytest.mark.parametrize("study", ANALYSED, ids=[p.name for p in ANALYSED])
def test_analyze_all_reproduces_the_committed_numbers(study, tmp_path):
    results, skipped, _ = report.analyze("all", study / "landscape", record_dirs(study),
                                         tmp_path, cache_dir=tmp_path / "cache")
    assert not skipped, skipped
    for result in results:
        name = f"{result.name}.json"
        committed = json.loads((study / "analysis" / name).read_text())
        assert json.loads((tmp_path / name).read_text()) == committed, name
