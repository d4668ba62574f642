"""`analyze all` end to end on a 2x2 study (fake records), the report in a real browser, the CLI."""

import json
import re
import os
import shutil
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import matplotlib.collections as mcoll
import matplotlib.image as mimage
import numpy as np
import pytest

from analysis import figures, registry, report
from analysis.coopt_numbers import smoothing_window
from analysis.landscape import load
from analysis.robustness import GROUPS
from analysis.stats import moving_average, significance_stars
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
def drawn():
    """The matplotlib Figure of every PNG the study's analyses save, by file name (``study``
    fills it)."""
    return {}


@pytest.fixture(scope="module")
def study(tmp_path_factory, drawn):
    root = tmp_path_factory.mktemp("study")
    land, dirs = write_fake_study(root, generations=15, runs=3)
    save = figures.save

    def recording_save(fig, path):
        drawn[Path(path).name] = fig
        return save(fig, path)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "save", recording_save)
        results, skipped, path = report.analyze("all", land, dirs, root / "out", cache_dir=root / "cache")
    return root, land, dirs, results, skipped, path


def test_all_writes_every_analysis(study):
    root, _, _, results, skipped, path = study
    # the learning analysis applies to records with --learning only (tests/test_analysis_learning.py)
    assert skipped == {} and [r.name for r in results] == [a for a in registry.ANALYSES if a != "learning"]
    for r in results:
        numbers = json.loads((root / "out" / f"{r.name}.json").read_text())
        assert set(ISSUE_KEYS[r.name]) <= set(numbers), r.name
        assert r.figures and all(p.exists() for p in r.figures)
        assert r.summary
    cf = json.loads((root / "out" / "counterfactual.json").read_text())["algorithms"]
    assert set(cf) == {"afpo", "map-elites", "mip"}
    for entry in cf.values():
        # generations 0..14: the selections of generations 1..14 of 3 runs replay
        assert len(entry["accuracy"]) == len(entry["accuracy_body"]) == 14
        assert entry["replay_check"]["reproduced"] == entry["replay_check"]["generations"] == 42
    text = path.read_text()
    assert text.count("<section") == len(results) and text.count("data:image/png;base64,") == sum(
        len(r.figures) for r in results)


# --- what each figure draws, against the numbers in its analysis's JSON -------------------------

def _close(actual, expected):
    np.testing.assert_allclose(np.asarray(actual, float), np.asarray(expected, float), rtol=1e-9, atol=1e-12,
                               equal_nan=True)


def _lines(ax) -> dict:
    return {line.get_label(): line for line in ax.lines}


def _scatters(ax, size=None) -> list:
    """The axes' scatter collections (of marker area ``size``), in drawing order."""
    found = [c for c in ax.collections if isinstance(c, mcoll.PathCollection)]
    return [c for c in found if size is None or (len(c.get_sizes()) and c.get_sizes()[0] == size)]


def _labelled(ax) -> dict:
    return {c.get_label(): np.asarray(c.get_offsets(), float) for c in _scatters(ax)}


def _vertical(ax) -> list[float]:
    """x of every axvline (a line at one x spanning the axes)."""
    return sorted(float(line.get_xdata()[0]) for line in ax.lines
                  if len(line.get_xdata()) == 2 and line.get_xdata()[0] == line.get_xdata()[1]
                  and list(line.get_ydata()) == [0, 1])


def _groups_drawn(ax, i: int) -> tuple[np.ndarray, np.ndarray]:
    """``figures.distributions`` group ``i``: (y of its jittered points, y of its marker at x = i)."""
    points = np.vstack([np.asarray(c.get_offsets(), float).reshape(-1, 2) for c in _scatters(ax)])
    near = points[np.abs(points[:, 0] - i) < 0.5]
    return near[near[:, 0] != i, 1], near[near[:, 0] == i, 1]


def _tick_labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_xticklabels()]


def _check_violins(ax, numbers):
    algorithms = numbers["algorithms"]
    labels = _tick_labels(ax)
    assert len(labels) == len(algorithms)
    for i, (algorithm, s) in enumerate(algorithms.items()):
        assert labels[i].startswith(figures.label(algorithm))
        assert ("one value" in labels[i]) == s["all_same_fitness"]
        points, marker = _groups_drawn(ax, i)
        _close(np.sort(points), np.sort(s["champion_fitness"]))        # one dot per run champion
        _close(marker, [s["mean"]])                                      # the red cross
    thr = numbers["near_optimal_threshold"]
    _close(_lines(ax)[f"near-optimal threshold {thr:.2f}"].get_ydata(), [thr, thr])
    stars = [significance_stars(t["p_value"]) for t in numbers["mann_whitney"]]
    assert sorted(t.get_text() for t in ax.texts) == sorted(s for s in stars if s)


def _ranking(fig, n, study):
    ax, = fig.axes
    assert ax.get_title() == registry.ANALYSES["ranking"].title
    lines, drawn_curves = _lines(ax), 0
    for key, rho in n["spearman"].items():
        label = f"top {key.split('_')[1]}% ({n['n_bodies_in'][key]:,} bodies)"
        if rho is None:
            assert len(lines[f"{label}: {n['no_curve_reason'][key]}, not drawn"].get_xdata()) == 0
            continue
        _close(lines[label].get_xdata(), np.arange(1, n["n_generations"] + 1))
        _close(lines[label].get_ydata(), rho)
        drawn_curves += 1
    assert drawn_curves and sum(len(line.get_xdata()) == n["n_generations"] for line in ax.lines) == drawn_curves


def _distribution(fig, n, study):
    ax, = fig.axes
    edges, counts = np.asarray(n["histogram"]["edges"]), np.asarray(n["histogram"]["counts"])
    assert len(ax.patches) == len(counts) and counts.sum() == n["n_bodies"]
    _close([b.get_height() for b in ax.patches], counts)
    _close([b.get_x() for b in ax.patches], edges[:-1])
    _close([b.get_width() for b in ax.patches], np.diff(edges))
    f = n["functional"]
    _close(_vertical(ax), sorted([n["nonfunctional_below"], f["mean"], f["median"], n["max"]]))
    floor = next(line for line in ax.lines if line.get_xdata()[0] == n["nonfunctional_below"])
    assert floor.get_label().endswith(f"hardly move ({n['n_nonfunctional']:,})")
    assert ax.get_title() == f"Fitness of all {n['n_bodies']:,} bodies (as swept)"


def _distribution_by_actuators(fig, n, study):
    land = load(study[1])
    top, bottom = fig.axes
    by_count = {k: land.initial[land.n_active == int(k)] for k in n["by_n_active"]}
    share = land.n_active / (land.n_active + land.n_passive)
    by_share = {k: land.initial[share == float(Fraction(k))] for k in n["by_active_share"]}
    for ax, groups, stats, labels in (
            (top, by_count, n["by_n_active"], list(n["by_n_active"])),
            (bottom, by_share, n["by_active_share"], [f"{100 * float(Fraction(k)):.0f}%" for k in n["by_active_share"]])):
        assert _tick_labels(ax) == labels
        assert [t.get_text() for t in ax.texts] == [f"{s['count']:,}" for s in stats.values()]
        for i, (key, s) in enumerate(stats.items()):
            points, marker = _groups_drawn(ax, i)
            assert len(points) == s["count"] == len(groups[key])            # every body a dot (n <= 400)
            _close(np.sort(points), np.sort(groups[key]))
            _close([points.min(), points.max()], [s["min"], s["max"]])
            _close(marker, [s["max"]])                                       # the best-of-group bar


def _ruggedness(fig, n, study):
    keys = {"nearest_local_max": ("mean_distance_to_nearest_local_max", f"({n['n_local_maxima']:,})"),
            "global_max": ("mean_distance_to_global_max", "global maximum"),
            "near_optimal_local_max": ("mean_distance_to_near_optimal_local_max",
                                       f"({n['n_near_optimal_local_maxima']:,})")}
    assert len(fig.axes) == 3
    for ax, (key, (mean_key, in_title)) in zip(fig.axes, keys.items()):
        counts = np.asarray(n["distance_counts"][key], float)
        assert counts.sum() + n["n_unreachable"][key] == n["n_bodies"]
        _close([b.get_height() for b in ax.patches], 100 * counts / counts.sum())
        _close([b.get_x() + b.get_width() / 2 for b in ax.patches], np.arange(len(counts)))
        _close(_vertical(ax), [n[mean_key]])
        assert in_title in ax.get_title()
    assert f"fitness >= {n['near_optimal_local_max_threshold']:.2f})" in fig.get_suptitle()


def _landscape_update(fig, n, study):
    ax, = fig.axes
    drawn = _labelled(ax)
    unchanged = drawn.pop(f"unchanged ({n['n_bodies'] - n['n_updated']:,})")
    assert len(unchanged) == n["n_bodies"] - n["n_updated"]
    _close(unchanged[:, 1], unchanged[:, 0])
    assert set(drawn) == {f"raised by {figures.label(a)} ({k:,})" for a, k in n["n_updated_by_algorithm"].items()}
    for a, k in n["n_updated_by_algorithm"].items():
        assert len(drawn[f"raised by {figures.label(a)} ({k:,})"]) == k
    raised = np.vstack(list(drawn.values()))
    gain = raised[:, 1] - raised[:, 0]
    assert len(raised) == n["n_updated"] and (gain > 0).all()
    _close([gain.mean(), gain.max()], [n["mean_gain"], n["max_gain"]])
    _close(max(raised[:, 1].max(), unchanged[:, 1].max()), n["updated_max"])
    _close(max(raised[:, 0].max(), unchanged[:, 0].max()), n["initial_max"])


def _champions(fig, n, study):
    ax, = fig.axes
    _check_violins(ax, n)
    for a, s in n["algorithms"].items():
        assert f"{figures.label(a)} {s['n_reaching_near_optimal']} of {s['n_runs']}" in ax.get_title()


def _champions_local_maxima(fig, n, study):
    ax, = fig.axes
    drawn = _labelled(ax)
    algorithms = list(n["algorithms"])
    assert len(drawn) == len(algorithms)
    for k, a in enumerate(algorithms):
        s = n["algorithms"][a]
        xy = drawn[f"{figures.label(a)}: {s['n_local_maxima']} of {s['n_runs']} at a local maximum"]
        _close(xy[:, 0], s["champion_fitness"])
        _close(xy[:, 1] - (k - (len(algorithms) - 1) / 2) * 0.12, s["uphill_steps_to_local_max"])
    _close(_vertical(ax), [n["near_optimal_threshold"]])


def _fitness_change(fig, n, study):
    ax, = fig.axes
    lines = _lines(ax)
    for a, entry in n["algorithms"].items():
        for value, suffix in (("observed", " (observed)"), ("true", "* (in T)")):
            line = lines[figures.label(a) + suffix]
            _close(line.get_xdata(), np.arange(1, entry["n_generations"] + 1))
            _close(line.get_ydata(), entry[value]["mean"])
    bands = iter([c for c in ax.collections if isinstance(c, mcoll.PolyCollection)])
    for a, entry in n["algorithms"].items():
        for value in ("observed", "true"):                          # each curve's bootstrap band
            corners = np.vstack([path.vertices for path in next(bands).get_paths()])
            x = np.arange(1, entry["n_generations"] + 1, dtype=float)
            for edge in ("low", "high"):
                want = np.c_[x, np.asarray(entry[value][edge], float)]
                want = want[np.isfinite(want[:, 1])]
                assert all(np.isclose(corners, w).all(axis=1).any() for w in want), (a, value, edge)
    assert next(bands, None) is None
    assert f"{n['window']}-generation moving average" in ax.get_title()


def _counterfactual(fig, n, study):
    window = smoothing_window(max(e["n_generations"] for e in n["algorithms"].values()))
    assert len(fig.axes) == 2
    for ax, key in zip(fig.axes, ("accuracy", "accuracy_body")):
        lines = _lines(ax)
        assert len(lines) == len(n["algorithms"])
        for a, entry in n["algorithms"].items():
            line = lines[f"{figures.label(a)} (mean {entry[f'mean_{key}']:.2f})"]
            curve = np.asarray(entry[key], float)
            assert len(curve) == entry["n_generations"]
            _close(line.get_xdata(), np.arange(1, len(curve) + 1))
            _close(line.get_ydata(), moving_average(curve, window))


def _morph_only(fig, n, study):
    ax, = fig.axes
    assert "morph-only" in n["algorithms"]
    _check_violins(ax, n)


def _coop_vs_control(fig, n, study):
    ax, = fig.axes
    bodies = n["bodies"]
    control, initial = _scatters(ax, 26), _scatters(ax, 300)
    assert len(control) == len(initial) == len(bodies)
    for i, (b, c, t) in enumerate(zip(bodies, control, initial)):
        xy = np.asarray(c.get_offsets(), float).reshape(-1, 2)
        assert len(xy) == b["n_control_runs"]
        _close(np.sort(xy[:, 1]), np.sort(b["control_only_fitness"]))
        _close(np.asarray(t.get_offsets(), float), [[i, b["initial_fitness"]]])
    stars = np.vstack([np.asarray(c.get_offsets(), float) for c in _scatters(ax, 220)])
    with_coop = [(i, b["coop_best"]) for i, b in enumerate(bodies) if b["coop_best"] is not None]
    _close(stars, with_coop)
    top, = ax.child_axes
    labels = _tick_labels(top)
    for b, text in zip(bodies, labels):
        if b["p_control_reaches"] is None:
            assert text == f"P: n/a ({b['n_control_runs']} runs)"
        else:
            assert text.endswith(f"; {b['control_reaching']['n_reaching']} of {b['n_control_runs']} reach it")
    assert len(labels) == len(bodies) and len(ax.artists) == len(bodies)   # a drawn body under each


def _coop_vs_control_lineage(fig, n, study):
    rows = [b for b in n["bodies"] if b["coop_best"] is not None]
    lineage_axes = fig.axes[::2]
    assert len(fig.axes) == 2 * len(rows)
    for ax, b in zip(lineage_axes, rows):
        assert ax.get_title() == f"#{b['rank']} body {b['body_id']} ({b['body']})"
        lines = _lines(ax)
        coop = lines[f"best co-optimized lineage ({figures.label(b['coop_algorithm'])})"]
        _close(coop.get_ydata()[-1], b["coop_best"])                  # it ends at the best individual
        assert np.all(np.diff(coop.get_xdata()) > 0)                   # ancestors in generation order
        control = [line for line in ax.lines if line is not coop]
        assert len(control) == b["n_control_runs"]
        _close(sorted(line.get_ydata()[-1] for line in control), np.sort(b["control_only_fitness"]))


def _robustness(fig, n, study):
    groups = [g for g in GROUPS if g in n["groups"]]
    assert len(fig.axes) == len(groups)
    for ax, group in zip(fig.axes, groups):
        rows = sorted((i for i in n["individuals"] if i["group"] == group), key=lambda i: -i["stored"])
        assert len(rows) == n["groups"][group]["n"]
        x = np.arange(len(rows))
        median, = _scatters(ax, 14)
        stored, = _scatters(ax, 60)
        _close(median.get_offsets(), np.c_[x, [i["median"] for i in rows]])
        _close(stored.get_offsets(), np.c_[x, [i["stored"] for i in rows]])
        ranges, = [c for c in ax.collections if isinstance(c, mcoll.LineCollection)]
        _close(np.array(ranges.get_segments()), [[[k, i["low"]], [k, i["high"]]] for k, i in enumerate(rows)])
        assert ax.get_title() == f"{figures.label(group)}: bias {n['groups'][group]['mean_upward_bias']:+.2f}"
        threshold, = ax.lines
        _close(threshold.get_ydata(), [n["near_optimal_threshold"]] * 2)
    assert fig.axes[0].collections[0].get_label() == f"{n['perturbation']['n']} perturbations (range)"
    assert f"perturbations of {n['perturbation']['relative']:g}" in fig.get_suptitle()


FIGURE_CHECKS = {
    "ranking.png": _ranking, "distribution.png": _distribution,
    "distribution-by-actuators.png": _distribution_by_actuators, "ruggedness.png": _ruggedness,
    "landscape-update.png": _landscape_update, "champions.png": _champions,
    "champions-local-maxima.png": _champions_local_maxima, "fitness-change.png": _fitness_change,
    "counterfactual.png": _counterfactual, "morph-only.png": _morph_only,
    "coop-vs-control.png": _coop_vs_control, "coop-vs-control-lineage.png": _coop_vs_control_lineage,
    "robustness.png": _robustness,
}


def test_every_figure_is_checked_and_written_as_drawn(study, drawn):
    """Each figure an analysis returns was drawn once through figures.save and written as a PNG
    of that figure's size (110 dpi)."""
    results = study[3]
    paths = [p for r in results for p in r.figures]
    assert sorted(p.name for p in paths) == sorted(drawn) == sorted(FIGURE_CHECKS)
    for p in paths:
        fig = drawn[p.name]
        height, width = mimage.imread(p).shape[:2]
        assert (width, height) == (round(fig.get_figwidth() * 110), round(fig.get_figheight() * 110)), p.name


@pytest.mark.parametrize("name", [a for a in registry.ANALYSES if a != "learning"])
def test_figures_draw_the_numbers_of_the_json(study, drawn, name):
    root, _, _, results, _, _ = study
    result, = [r for r in results if r.name == name]
    numbers = json.loads((root / "out" / f"{name}.json").read_text())
    for path in result.figures:
        FIGURE_CHECKS[path.name](drawn[path.name], numbers, study)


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
            label = report._label(rows[-1][0])
            assert "".join(label.split()) in flat, (result.name, label)


def test_number_tables_show_readable_labels_that_wrap_between_words(study):
    assert report._label("by_n_active.3.q75") == "3 actuators · 75th percentile"
    assert report._label("algorithms.map-elites.mean_accuracy") == "MAP-Elites · mean accuracy"
    assert report._label("n_updated_by_algorithm.mip") == "bodies raised by MIP"
    page = (study[0] / "out" / "report.html").read_text()
    cells = re.findall(r"<tr><td title='[^']*'>([^<]*)</td>", page)
    assert cells and not any("_" in cell for cell in cells), [c for c in cells if "_" in c][:5]
    assert "word-break: break-all" not in page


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


def test_cli_analyze_all_prints_each_findings_sentence(study, tmp_path):
    root, land, _, _, _, _ = study
    result = _cli("analyze", "all", "--landscape", str(land), "--out", str(tmp_path), cache=root / "cache")
    assert result.returncode == 0, result.stderr
    written = sorted(p.stem for p in tmp_path.glob("*.json") if p.stem != "report")
    assert len(written) >= 3, written
    for name in written:
        (line,) = [line for line in result.stdout.splitlines() if line.startswith(f"{name}: ")]
        sentence = line[len(name) + 2:]
        assert len(sentence.split()) >= 6 and ".png" not in sentence, line


def test_analyses_of_t_say_when_t_cannot_support_their_finding(study, tmp_path):
    from analysis.registry import ANALYSES
    from analysis.stats import MIN_WALKING_BODIES, WALKS_FROM, t_support

    assert t_support(np.r_[np.full(MIN_WALKING_BODIES, WALKS_FROM), np.full(50, -5.0)]) is None
    short = t_support(np.r_[np.full(MIN_WALKING_BODIES - 1, WALKS_FROM), np.full(50, -5.0)])
    assert short["n_walking"] == MIN_WALKING_BODIES - 1 and short["n_bodies"] == 69
    # a landscape of bodies that hardly move (every T below -4.7), as after the quick-start sweep
    land, dirs = write_fake_study(tmp_path / "noise", generations=8, runs=3, spread=0.3)
    for name in ("counterfactual", "fitness-change", "morph-only"):
        result = report.analyze(name, land, dirs, tmp_path / "out", cache_dir=tmp_path / "cache")
        numbers = json.loads((tmp_path / "out" / f"{name}.json").read_text())
        assert ANALYSES[name].reads_t and numbers["t_support"]["supported"] is False, name
        assert numbers["t_support"]["n_walking"] == 0
        assert result.summary.startswith("T cannot support this finding: only 0 of 112 bodies walk")
    # the study's T (most bodies walk) supports them: nothing is added
    root, land, dirs, _, _, _ = study
    assert "t_support" not in json.loads((root / "out" / "counterfactual.json").read_text())
    distribution = report.analyze("distribution", tmp_path / "noise" / "landscape", [], tmp_path / "d")
    assert "t_support" not in distribution.numbers      # the landscape as swept: no T to rank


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


def test_findings_figures_put_each_study_in_its_own_panel(study, tmp_path, monkeypatch):
    """One figure per analysis, one panel per study: a study's panel is drawn from its JSON (the
    ranking's curves, the landscape's histogram), a study without the analysis says so."""
    from analysis import findings_figures
    root = study[0]
    drawn, save = {}, figures.save

    def recording_save(fig, path):
        drawn[Path(path).name] = fig
        return save(fig, path)
    monkeypatch.setattr(figures, "save", recording_save)
    paths = findings_figures.plot_findings({"fake": root / "out", "empty": tmp_path}, tmp_path / "figures")
    assert [p.name for p in paths] == [f"{name}.png" for name, _, _ in findings_figures.PANELS]
    assert all(p.exists() for p in paths)
    ranking = json.loads((root / "out" / "ranking.json").read_text())
    fake, empty = drawn["ranking.png"].axes
    curves = [line for line in fake.get_lines() if len(line.get_xdata()) > 2]
    assert len(curves) == sum(v is not None for v in ranking["spearman"].values())
    assert [t.get_text() for t in empty.texts] == ["no ranking analysis"] and not empty.axison
    counts = json.loads((root / "out" / "distribution.json").read_text())["histogram"]["counts"]
    fake = drawn["distribution.png"].axes[0]
    assert np.array_equal(fake.patches[0].get_data().values, counts)
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "ruggedness.json").write_text("{}")
    with pytest.raises(ValueError, match="ruggedness.json: not an `analyze ruggedness` output"):
        findings_figures.plot_findings({"bad": tmp_path / "bad"}, tmp_path / "figures")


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
    assert "all bodies 164, top 5% never, top 1%: too few bodies (n < 10) (of 300)" in row


def test_findings_coop_vs_control_prints_predictive_probabilities(tmp_path):
    bodies = [{"p_control_reaches": p} for p in (0.99999999999928, 0.0070, None)]
    numbers = {"n_top": 3, "bodies": bodies, "n_p_below_0_01": 1, "n_with_control_runs": 3, "n_with_p": 2,
               "min_control_runs": 5}
    row = _finding(tmp_path, "coop-vs-control", numbers, "Co-optimization beats")
    assert "1 of 2 bodies with P(control-only ≥ co-op) < 0.01 (Student-t predictive: > 0.999, 0.0070)" in row
    none = _finding(tmp_path, "coop-vs-control", {**numbers, "n_with_p": 0}, "Co-optimization beats")
    assert "no probability: no top-3 body has at least 5 control-only runs" in none
