"""`analyze all` end to end on a 2x2 study (fake records), the report in a real browser, the CLI."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from analysis import registry, report
from fake_coopt import write_fake_study

ROOT = Path(__file__).resolve().parents[1]
ISSUE_KEYS = {
    "ruggedness": ["n_local_maxima", "mean_distance_to_nearest_local_max", "mean_distance_to_global_max",
                   "mean_distance_to_near_optimal_local_max", "near_optimal_local_max_threshold",
                   "near_optimal_threshold", "n_near_optimal"],
    "ranking": ["spearman", "n_bodies_in"],
    "distribution": ["histogram", "by_n_active", "by_active_share"],
    "champions": ["near_optimal_threshold", "algorithms", "mann_whitney"],
    "fitness-change": ["algorithms", "window"],
    "counterfactual": ["algorithms"],
    "morph-only": ["algorithms", "mann_whitney", "morph_only_vs"],
    "coop-vs-control": ["bodies", "n_p_below_0_01"],
    "landscape-update": ["n_updated", "n_updated_by_algorithm"],
    "robustness": ["perturbation", "groups", "top_bodies", "coop_vs_control", "individuals"],
}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    land, dirs = write_fake_study(root, generations=15, runs=3)
    results, skipped, path = report.analyze("all", land, dirs, root / "out", cache_dir=root / "cache")
    return root, land, dirs, results, skipped, path


def test_all_writes_every_analysis(study):
    root, _, _, results, skipped, path = study
    assert skipped == {} and [r.name for r in results] == list(registry.ANALYSES)
    for r in results:
        numbers = json.loads((root / "out" / f"{r.name}.json").read_text())
        assert set(ISSUE_KEYS[r.name]) <= set(numbers), r.name
        assert r.figures and all(p.exists() and p.stat().st_size > 5_000 for p in r.figures)
        assert r.summary
    cf = json.loads((root / "out" / "counterfactual.json").read_text())["algorithms"]
    assert set(cf) == {"afpo", "map-elites", "mip"}
    for entry in cf.values():
        assert len(entry["accuracy"]) == len(entry["accuracy_body"]) == 15
        assert entry["replay_check"]["reproduced"] == entry["replay_check"]["generations"] == 45
    text = path.read_text()
    assert text.count("<section") == len(results) and text.count("data:image/png;base64,") == sum(
        len(r.figures) for r in results)


def test_all_without_runs_skips_the_record_analyses(study, tmp_path):
    _, land, _, _, _, _ = study
    results, skipped, path = report.analyze("all", land, [], tmp_path, cache_dir=tmp_path / "cache")
    assert [r.name for r in results] == [a.name for a in registry.ANALYSES.values() if not a.needs_records]
    assert set(skipped) == {a.name for a in registry.ANALYSES.values() if a.needs_records} and "Not run" in path.read_text()


def test_an_updated_landscape_is_used_as_t(study, tmp_path):
    root, land, dirs, _, _, _ = study
    manifest = report.write_update(land, dirs, tmp_path / "upd")
    assert manifest["n_updated"] == json.loads((root / "out" / "landscape-update.json").read_text())["n_updated"]
    again = report.analyze("champions", tmp_path / "upd", dirs[:1], tmp_path / "o", cache_dir=tmp_path / "c")
    first = json.loads((root / "out" / "champions.json").read_text())
    assert again.numbers["near_optimal_threshold"] == pytest.approx(first["near_optimal_threshold"])
    with pytest.raises(ValueError, match="already an updated landscape"):
        report.write_update(tmp_path / "upd", dirs, tmp_path / "upd2")


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def test_report_renders_in_a_headless_browser(study):
    sync_api = pytest.importorskip("playwright.sync_api")
    executable = _chromium()
    _, _, _, results, _, path = study
    with sync_api.sync_playwright() as p:
        try:
            browser = p.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        except Exception as err:  # no browser binary on this machine
            pytest.skip(f"no Chromium to launch: {err}")
        page = browser.new_page()
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(path.resolve().as_uri())
        images = page.eval_on_selector_all("img", "els => els.map(e => e.complete && e.naturalWidth > 0)")
        sections = page.eval_on_selector_all("section h2", "els => els.map(e => e.textContent)")
        browser.close()
    assert images and all(images) and len(images) == sum(len(r.figures) for r in results)
    assert len(sections) == len(results) and not errors


def test_report_prints_to_pdf_whole_in_headless_chromium(study, tmp_path):
    """The report printed by a real Chromium (Debian's, installed by .ci/run): every section
    and the last row of every number table are on the pages (no scroll box cuts them off)."""
    executable, pdftotext = _chromium(), shutil.which("pdftotext")
    if executable is None or pdftotext is None:
        if os.environ.get("CI"):
            pytest.fail("CI must have chromium and pdftotext (.ci/run installs them)")
        pytest.skip("needs chromium and pdftotext (Debian: chromium, poppler-utils)")
    _, _, _, results, _, path = study
    pdf = tmp_path / "report.pdf"
    subprocess.run([executable, "--headless", "--no-sandbox", "--disable-gpu", "--no-pdf-header-footer",
                    f"--print-to-pdf={pdf}", path.resolve().as_uri()], capture_output=True, timeout=300,
                   env={**os.environ, "HOME": str(tmp_path)})
    assert pdf.exists() and pdf.read_bytes()[:4] == b"%PDF"
    text = subprocess.run([pdftotext, str(pdf), "-"], capture_output=True, text=True,
                          timeout=120).stdout
    flat = "".join(text.split())                 # table cells wrap long keys over lines
    for result in results:
        assert "".join(registry.ANALYSES[result.name].title.split()) in flat, result.name
        rows = report._flat_numbers(result.numbers)
        if rows:
            assert "".join(rows[-1][0].split()) in flat, (result.name, rows[-1][0])


def _cli(*args, cache):
    env = {**os.environ, "VOXTAICHI_CACHE": str(cache)}
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600, env=env)


def test_cli_analyze(study, tmp_path):
    root, land, dirs, _, _, _ = study
    result = _cli("analyze", "counterfactual", "--landscape", str(land), *sum((["--runs", str(d)] for d in dirs[:2]), []),
                  "--out", str(tmp_path), cache=root / "cache")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "counterfactual.json").exists() and "counterfactual.png" in result.stdout
    missing = _cli("analyze", "champions", "--landscape", str(land), "--out", str(tmp_path), cache=root / "cache")
    assert missing.returncode == 2 and "give --runs" in missing.stderr and "Traceback" not in missing.stderr
    update = _cli("landscape", "update", "--landscape", str(land), "--runs", str(dirs[0]), "--out", str(tmp_path / "u"),
                  cache=root / "cache")
    assert update.returncode == 0, update.stderr
    assert "updated" in update.stdout and (tmp_path / "u" / "manifest.json").exists()


def test_analysis_imports_without_taichi():
    code = ("import sys, analysis.report, analysis.coopt_stats, analysis.landscape_stats, analysis.inputs; "
            "assert 'taichi' not in sys.modules, 'analysis imported taichi'")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr


def test_findings_table_reads_each_study_from_its_json(study, tmp_path):
    from analysis.findings import FINDINGS, findings_table
    root = study[0]
    table = findings_table({"fake": root / "out", "empty": tmp_path})
    lines = table.splitlines()
    assert len(lines) == 2 + len(FINDINGS) and lines[0] == "| finding | paper (3x3) | fake | empty |"
    rugged = json.loads((root / "out" / "ruggedness.json").read_text())
    row = next(line for line in lines if line.startswith("| Ruggedness"))
    assert f"| {rugged['mean_distance_to_nearest_local_max']:.2f} / " in row
    assert all(line.endswith("| n/a |") for line in lines[2:])  # the empty study has no analysis
    champions = json.loads((root / "out" / "champions.json").read_text())["algorithms"]
    near = " / ".join(str(champions[a]["n_reaching_near_optimal"]) for a in ("afpo", "map-elites", "mip"))
    assert any(line.startswith("| Run champions near-optimal") and f"| {near} of " in line for line in lines)
    with pytest.raises(ValueError, match="no such analysis directory"):
        findings_table({"x": tmp_path / "missing"})


def test_findings_table_reads_a_landscape_without_functional_bodies(tmp_path):
    """A landscape trained too briefly has no body above -4.4: its distribution finding says so
    instead of failing on the missing functional statistics."""
    from analysis.findings import findings_table
    numbers = {"n_bodies": 10, "n_nonfunctional": 10, "max": -4.82, "functional": {"count": 0}}
    (tmp_path / "distribution.json").write_text(json.dumps(numbers))
    row = next(line for line in findings_table({"brief": tmp_path}).splitlines()
               if line.startswith("| Fitness distribution"))
    assert row.endswith("| 100% below -4.4; no functional body; best -4.82 |")


def _finding(tmp_path, name: str, numbers: dict, row: str) -> str:
    from analysis.findings import findings_table
    (tmp_path / f"{name}.json").write_text(json.dumps(numbers))
    return next(line for line in findings_table({"s": tmp_path}).splitlines() if line.startswith(f"| {row}"))


def test_findings_say_a_group_is_constant_and_floor_p(tmp_path):
    """All morph-only runs on one body: the row says so, and p prints as p < 1e-6, not 2.1e-27."""
    mo = {"n_runs": 100, "median": -1.70, "max": -1.70, "n_reaching_near_optimal": 100,
          "all_same_fitness": True, "n_distinct_bodies": 1}
    tests = [{"a": a, "b": "morph-only", "p_value": 2.1e-27, "reason": None} for a in ("afpo", "mip")]
    tests.append({"a": "map-elites", "b": "morph-only", "p_value": None, "reason": "too few runs (n < 3 in a group)"})
    row = _finding(tmp_path, "morph-only", {"algorithms": {"morph-only": mo}, "mann_whitney": tests}, "Morphology-only")
    assert "every run on the same body (fitness -1.70)" in row and "AFPO p < 1e-6" in row and "e-27" not in row
    assert "MAP-Elites not tested (too few runs (n < 3 in a group))" in row


def test_findings_ranking_names_groups_too_small_for_a_curve(tmp_path):
    numbers = {"n_generations": 300, "stays_above_0_9_from": {"top_100": 164, "top_5": None, "top_1": None},
               "no_curve_reason": {"top_100": None, "top_5": None, "top_1": "too few bodies (n < 10)"}}
    row = _finding(tmp_path, "ranking", numbers, "Ranking")
    assert "all 164, top 5% never, top 1%: too few bodies (n < 10) (of 300)" in row


def test_findings_coop_vs_control_prints_predictive_probabilities(tmp_path):
    bodies = [{"p_control_reaches": p} for p in (0.99999999999928, 0.0070, None)]
    numbers = {"n_top": 3, "bodies": bodies, "n_p_below_0_01": 1, "n_with_control_runs": 3, "n_with_p": 2,
               "min_control_runs": 5}
    row = _finding(tmp_path, "coop-vs-control", numbers, "Co-optimization beats")
    assert "1 of 2 bodies with P(control-only ≥ co-op) < 0.01 (Student-t predictive: > 0.999, 0.0070)" in row
    none = _finding(tmp_path, "coop-vs-control", {**numbers, "n_with_p": 0}, "Co-optimization beats")
    assert "no probability: no top-3 body has at least 5 control-only runs" in none
