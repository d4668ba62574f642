"""The committed reproduction studies (studies/GRID/) rerun: `analyze all` on their committed
records gives exactly the committed analysis numbers (docs/reproduction.md quotes them)."""

import json
import math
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


# Analysis numbers may differ in the last bits between CPUs: scipy's BCa bootstrap sums with
# NumPy's vector kernels, whose grouping depends on the vector width. Measured on the 2x2 study
# with NumPy's AVX-512 kernels against its AVX2 ones (NPY_DISABLE_CPU_FEATURES=X86_V4): 23
# bootstrap band values of fitness-change.json differ, by at most 6 ulp; every other number is
# identical. The records themselves are compared nowhere here: they are exact.
ULPS = 16


def assert_same_numbers(got, want, path=""):
    """Equal JSON, floats within ULPS units in the last place."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), path
        for key in want:
            assert_same_numbers(got[key], want[key], f"{path}/{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same_numbers(g, w, f"{path}[{i}]")
    elif isinstance(want, float) and isinstance(got, float) and math.isfinite(want):
        assert abs(got - want) <= ULPS * math.ulp(max(abs(got), abs(want))), (path, got, want)
    else:
        assert got == want, (path, got, want)


def test_number_comparison_is_tight():
    assert_same_numbers({"a": [1.0, 2]}, {"a": [1.0 + 8 * math.ulp(1.0), 2]})
    with pytest.raises(AssertionError):
        assert_same_numbers({"a": [1.0]}, {"a": [1.0 + 64 * math.ulp(1.0)]})
    with pytest.raises(AssertionError):
        assert_same_numbers({"a": 3}, {"a": 3.0000001})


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
        assert_same_numbers(json.loads((tmp_path / name).read_text()), committed, name)
