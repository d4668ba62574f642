"""Runs the analyses by name (``python cli.py analyze NAME``) and writes the one-page report.

``analyze(name, landscape_dir, run_dirs, out_dir)`` is the library entry point of every CLI
sub-command: it opens the inputs, runs one analysis (or all of them for "all"), and writes each
one's JSON next to its PNG figures; "all" also writes ``report.html``, every figure embedded
beside its numbers and a sentence saying what it shows, readable without a server.
"""

from __future__ import annotations

import base64
import html
import json
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis import figures, registry
from analysis.graph import default_cache_dir
from analysis.inputs import CooptRecords, read_runs
from analysis.landscape import Landscape, Update, load, true_fitness, write_updated_landscape
from analysis.result import Result, jsonable
from analysis.stats import t_support
from voxtaichi.morphology import enumerable

@dataclass
class Inputs:
    """What the analyses read: a landscape and, optionally, co-optimization records."""

    landscape: Landscape
    records: CooptRecords | None = None
    run_dirs: list = field(default_factory=list)
    cache_dir: Path | None = None
    _update: Update | None = field(default=None, repr=False)

    @property
    def update(self) -> Update:
        """The update defining T (computed once)."""
        if self._update is None:
            body_best = self.records.body_best() if self.records is not None and self.records.sources else None
            self._update = true_fitness(self.landscape, body_best)
        return self._update

    @property
    def T(self) -> np.ndarray:
        return self.update.fitness

    def need_records(self) -> CooptRecords:
        if self.records is None or not self.records.sources:
            raise ValueError("this analysis reads co-optimization records: give --runs DIR ...")
        return self.records


def open_inputs(landscape_dir, run_dirs=(), cache_dir=None) -> Inputs:
    """Opens a landscape directory and ``cli.py coopt`` output directories.

    Raises:
        ValueError: (LandscapeFileError, RecordsError) if a directory is unreadable, or the
            records' grid or task differs from the landscape's.
    """
    if landscape_dir is None:
        raise ValueError("give --landscape DIR (a sweep, an import or an update)")
    landscape = load(landscape_dir)
    records = read_runs(run_dirs) if run_dirs else None
    if records is not None:
        other = records.grids - {landscape.grid}
        if other:
            raise ValueError(f"the records are on grid(s) {sorted(other)}, the landscape on {landscape.grid}")
        other = records.tasks - {landscape.task["name"]}
        if other:
            raise ValueError(f"the records ran task(s) {sorted(other)}, the landscape "
                             f"{landscape.task['name']}: their fitness values are not comparable")
    return Inputs(landscape, records, list(run_dirs), cache_dir)


def run_one(name: str, inputs: Inputs, out_dir) -> Result:
    """Runs one analysis (``analysis.registry``) and writes its JSON (its figures are written
    by the analysis)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    spec = registry.analysis(name)
    if spec.needs_whole_space and not enumerable(inputs.landscape.grid):
        raise ValueError(f"{name} needs every body of the design space, and the "
                         f"{inputs.landscape.grid} space is swept over a sample "
                         f"({len(inputs.landscape.ids):,} bodies): it does not allow this analysis")
    result = spec.run(inputs, out_dir)
    unsupported = t_support(inputs.T, inputs.landscape.task) if spec.reads_t else None
    if unsupported is not None:             # the one criterion, said by every analysis of T
        result = dataclasses.replace(result, numbers={**result.numbers, "t_support": unsupported},
                                     summary=f"{unsupported['statement']}: {result.summary}")
    result.write_json(out_dir)
    return result


def run_all(inputs: Inputs, out_dir) -> tuple[list[Result], dict[str, str], Path]:
    """Every analysis whose inputs are there, then ``report.html``.

    Returns:
        (results, skipped {name: reason}, report path).
    """
    results, skipped = [], {}
    for name, spec in registry.ANALYSES.items():
        if spec.needs_records and (inputs.records is None or not inputs.records.sources) \
                and not (name == "landscape-update" and inputs.landscape.is_updated):
            skipped[name] = "no --runs given"
            continue
        if spec.needs_learning and not inputs.records.learns:
            continue  # an extension: the reports of runs without learning stay as they were
        try:
            results.append(run_one(name, inputs, out_dir))
        except ValueError as err:  # an input this analysis needs is missing or unusable
            skipped[name] = str(err)
    path = write_report(results, skipped, inputs, out_dir)
    return results, skipped, path


def analyze(name: str, landscape_dir, run_dirs=(), out_dir="analysis-out", cache_dir=None):
    """The CLI's entry point: ``name`` is one of ``analysis.registry.ANALYSES`` or "all".

    Returns:
        The Result, or for "all" ``run_all``'s (results, skipped, report path).
    """
    inputs = open_inputs(landscape_dir, run_dirs, default_cache_dir() if cache_dir is None else cache_dir)
    if name == "all":
        return run_all(inputs, out_dir)
    return run_one(name, inputs, out_dir)


def write_update(landscape_dir, run_dirs, out_dir) -> dict:
    """``cli.py landscape update``: writes the updated landscape (see
    ``analysis.landscape.write_updated_landscape``) and returns its manifest."""
    inputs = open_inputs(landscape_dir, run_dirs)
    if inputs.landscape.is_updated:
        raise ValueError(f"{landscape_dir}: already an updated landscape")
    inputs.need_records()
    return write_updated_landscape(inputs.landscape, inputs.update, out_dir, run_dirs)


# ------------------------------------------------------------------------------------- report
def _flat_numbers(numbers: dict, prefix: str = "", depth: int = 0, max_list: int = 6) -> list[tuple[str, str]]:
    """Short "key: value" rows of a result's numbers (long lists are left to the JSON file)."""
    rows = []
    for key, value in numbers.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            if depth < 3:
                rows += _flat_numbers(value, name + ".", depth + 1, max_list)
        elif isinstance(value, (list, tuple, np.ndarray)):
            seq = jsonable(value)
            if len(seq) <= max_list and all(not isinstance(v, (list, dict)) for v in seq):
                rows.append((name, ", ".join(_short(v) for v in seq)))
        else:
            rows.append((name, _short(jsonable(value))))
    return rows


_WORDS = {"n": "number of", "q25": "25th percentile", "q75": "75th percentile", "q2": "median",
          "min": "minimum", "max": "maximum", "sd": "standard deviation", "p": "p-value",
          "rho": "Spearman ρ", "T": "T", "id": "id", "ids": "ids", "by": "by", "s": "(s)"}
_GROUPS = {"by_n_active": "{} actuators", "by_active_share": "actuator share {}",
           "n_updated_by_algorithm": "bodies raised by {}"}


def _label(key: str) -> str:
    """A readable label for a dotted JSON key path (``by_n_active.3.q75`` -> "3 actuators ·
    75th percentile"): words for the abbreviations, spaces for underscores, so that a narrow
    column wraps between words, never inside one."""
    parts, out = key.split("."), []
    i = 0
    while i < len(parts):
        part = parts[i]
        if part == "algorithms" and i + 1 < len(parts):     # the algorithm's label says it
            i += 1
            continue
        value = parts[i + 1] if i + 1 < len(parts) else ""
        if part in _GROUPS and (value.replace("/", "").isdigit() or value in figures.LABELS):
            out.append(_GROUPS[part].format(figures.label(value)))
            i += 2
            continue
        if part in figures.LABELS:                 # an algorithm's name: its label
            out.append(figures.label(part))
        else:
            out.append(" ".join(_WORDS.get(w, w) for w in part.split("_")))
        i += 1
    return " · ".join(out)


def _short(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _image_tag(path: Path) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return (f'<img src="data:image/png;base64,{data}" alt="{html.escape(Path(path).name)}" '
            f'title="{html.escape(Path(path).name)}">')


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; padding: 0 1.5em; max-width: 1500px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 2em; border-bottom: 1px solid #ccc; }
.row { display: flex; gap: 1.5em; align-items: flex-start; flex-wrap: wrap; }
.figs { flex: 3 1 640px; } .figs img { max-width: 100%; display: block; margin-bottom: .8em; }
.nums { flex: 1 1 320px; font-size: .8em; }   /* no scroll box: printed and screenshotted whole */
.nums table { border-collapse: collapse; } .nums td { padding: 1px 6px; border-bottom: 1px solid #eee; }
.nums td:first-child { color: #555; overflow-wrap: normal; word-break: normal; hyphens: none; }
p.what { background: #f4f5f7; padding: .6em .9em; border-left: 3px solid #56B4E9; }
.skipped { color: #850e00; }
@media print { .row { display: block; } }   /* flex rows do not break across printed pages */
"""


def write_report(results: list[Result], skipped: dict[str, str], inputs: Inputs, out_dir) -> Path:
    """Writes ``report.html``: one section per analysis (figures embedded, numbers, a sentence)."""
    out_dir = Path(out_dir)
    lscape = inputs.landscape
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
             f"<title>voxtaichi analysis report</title><style>{_CSS}</style></head><body>",
             "<h1>Morphology-fitness landscape and co-optimization: analysis report</h1>",
             f"<p>Landscape: <code>{html.escape(str(lscape.directory))}</code> ({lscape.grid}, "
             f"{len(lscape):,} bodies{', already updated' if lscape.is_updated else ''}). "
             f"Records: {', '.join(f'<code>{html.escape(str(d))}</code>' for d in inputs.run_dirs) or 'none'}."
             " T, the landscape's fitness used by the co-optimization analyses, is the updated landscape; "
             "ranking, distribution and ruggedness describe the landscape as swept.</p>"]
    for result in results:
        rows = "".join(f"<tr><td title='{html.escape(k)}'>{html.escape(_label(k))}</td>"
                       f"<td>{html.escape(v)}</td></tr>"
                       for k, v in _flat_numbers(result.numbers))
        images = "".join(_image_tag(p) for p in result.figures)
        parts.append(f"<section id='{result.name}'><h2>{html.escape(registry.ANALYSES[result.name].title)}</h2>"
                     f"<p class='what'>{html.escape(result.summary)}</p><div class='row'>"
                     f"<div class='figs'>{images}</div><div class='nums'><p>All numbers: "
                     f"<a href='{result.name}.json'>{result.name}.json</a></p><table>{rows}</table></div>"
                     "</div></section>")
    if skipped:
        items = "".join(f"<li><b>{html.escape(n)}</b>: {html.escape(r)}</li>" for n, r in skipped.items())
        parts.append(f"<h2>Not run</h2><ul class='skipped'>{items}</ul>")
    parts.append("</body></html>")
    path = out_dir / "report.html"
    path.write_text("\n".join(parts), encoding="utf-8")
    (out_dir / "report.json").write_text(json.dumps(
        {"analyses": [r.name for r in results], "skipped": skipped,
         "figures": {r.name: [p.name for p in r.figures] for r in results},
         "inputs": {"landscape": str(lscape.directory), "runs": [str(d) for d in inputs.run_dirs]}},
        indent=1) + "\n")
    return path
