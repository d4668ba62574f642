"""The `analyze` group: one command per analysis of analysis.registry, `all`, `findings` and
`compare`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from commands.common import fail, note, user_errors

app = typer.Typer(no_args_is_help=True, help="The paper's analyses of a landscape and "
                  "co-optimization records: PNG figures and JSON numbers.")


def _analyze_command(name: str, help_text: str):
    def command(landscape: Optional[Path] = typer.Option(None, help="landscape directory (sweep, import or update)"),
                runs: Optional[list[Path]] = typer.Option(None, metavar="DIR", help="a `cli.py coopt` output directory (repeat)"),
                out: Path = typer.Option(Path("runs/analysis"), help="output directory")):
        from analysis.inputs import RecordsError
        from analysis.report import analyze
        if name == "all":
            note("analyze all: every analysis whose inputs are given (minutes on 2 cores for a study; "
                 "robustness re-simulates the champions) ...")
        try:
            result = analyze(name, landscape, runs or [], out)
        except (*user_errors(), RecordsError) as err:
            fail(str(err))
        if name == "all":
            results, skipped, report = result
            for r in results:                   # each finding's sentence, as the report has it
                typer.echo(f"{r.name}: {r.summary}")
                typer.echo(f"  ({out / (r.name + '.json')}; {', '.join(p.name for p in r.figures)})")
            for n, reason in skipped.items():
                typer.echo(f"{n}: not run ({reason})")
            typer.echo(f"wrote {report}")
        else:
            typer.echo(result.summary)
            typer.echo(f"wrote {out / (name + '.json')} and {', '.join(str(p) for p in result.figures)}")
    command.__doc__ = help_text
    app.command(name)(command)


def _analyze_commands() -> None:
    from analysis.registry import ALL_HELP, ANALYSES
    for spec in ANALYSES.values():
        _analyze_command(spec.name, spec.help)
    _analyze_command("all", ALL_HELP)


_analyze_commands()


@app.command("replay-check")
def analyze_replay_check(study: Optional[Path] = typer.Option(None, help="a study folder: its "
                                                               "analysis/report.json names the inputs"),
                         runs: Optional[list[Path]] = typer.Option(None, metavar="DIR", help="run folders "
                                                                   "instead of the study's (repeat)"),
                         landscape: Optional[Path] = typer.Option(None, help="the landscape (instead "
                                                                  "of the study's)"),
                         counterfactual: Optional[Path] = typer.Option(None, help="a counterfactual.json "
                                                                       "to check"),
                         check_generations: int = typer.Option(200, min=0, help="generations 1..N of each "
                                                               "run replayed with the recorded fitness")):
    """Recompute the counterfactual independently (own selection rules, no shared code).

    Replays every recorded selection of the co-optimizers' pool tables and compares the
    accuracies with a counterfactual.json; exits 1 if they differ by more than 1e-12 or if a
    generation replayed with the recorded fitness does not reproduce its recorded fates.
    """
    from analysis import independent_replay

    if study is None and not (runs and landscape):
        fail("give --study, or --runs with --landscape")
    argv = [*(["--study", str(study)] if study else []),
            *[a for r in runs or [] for a in ("--runs", str(r))],
            *(["--landscape", str(landscape)] if landscape else []),
            *(["--counterfactual", str(counterfactual)] if counterfactual else []),
            "--check-generations", str(check_generations)]
    raise typer.Exit(independent_replay.main(argv))


@app.command("findings")
def analyze_findings(study: list[str] = typer.Option(..., metavar="LABEL=DIR", help="LABEL=DIR: an `analyze all` output "
                                                      "directory (repeat, one per column)"),
                     figures: Path = typer.Option(None, help="also draw one figure per analysis "
                                                  "into this directory, one panel per study")):
    """The paper's findings beside each study's, as a markdown table (docs/reproduction.md);
    with --figures, the same studies side by side in one figure per analysis (docs/generality.md)."""
    from analysis.findings import findings_table
    from analysis.findings_figures import plot_findings
    studies = {}
    for item in study:
        label, sep, directory = item.partition("=")
        if not sep or not label or not directory:
            fail(f"--study must be LABEL=DIR, e.g. 2x2=studies/2x2/analysis; got {item!r}")
        studies[label] = Path(directory)
    try:
        typer.echo(findings_table(studies))
        if figures is not None:
            for path in plot_findings(studies, figures):
                typer.echo(f"wrote {path}", err=True)
    except user_errors() as err:
        fail(str(err))


@app.command("compare")
def analyze_compare(a: Path = typer.Option(..., help="the first landscape directory (the baseline), "
                                           "or a gait screen's CSV (`screen --out`)"),
                    b: Path = typer.Option(..., help="the second landscape of the same bodies "
                                           "(either side may be the gait screen)"),
                    labels: str = typer.Option("", help="LABEL_A,LABEL_B for the figure (default: "
                                               "the directory names)"),
                    name: str = typer.Option("compare", help="stem of the JSON and PNG files"),
                    out: Path = typer.Option(Path("runs/analysis"), help="output directory"),
                    common: bool = typer.Option(False, help="compare the bodies both hold (e.g. "
                                                "a replicate sweep of some of the bodies)"),
                    updated: bool = typer.Option(False, help="compare T (`landscape update` "
                                                 "directories) instead of the fitness as swept"),
                    robust: bool = typer.Option(False, help="a gait screen's median under "
                                                "perturbations (`screen --perturbations N`) "
                                                "instead of its screened value")):
    """Two landscapes of the same bodies (e.g. two trainers, or a trainer against each body's
    best open-loop gait): gain per body, rank agreement."""
    from analysis.landscape_compare import compare_landscapes
    pair = tuple(labels.split(",")) if labels else None
    if pair is not None and len(pair) != 2:
        fail(f"--labels must be two comma-separated names; got {labels!r}")
    try:
        result = compare_landscapes(a, b, out, labels=pair, name=name, common=common, updated=updated,
                                    robust=robust)
    except user_errors() as err:
        fail(str(err))
    typer.echo(result.summary)
    typer.echo(f"wrote {out / (name + '.json')} and {result.figures[0]}")
