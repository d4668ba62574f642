"""The `landscape` group: merge, import, verify, best, export, update, robust."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from commands.common import TYPER, fail, note, user_errors

app = typer.Typer(**TYPER, help="Landscape directories: import, export, verify, best, update, robust.")


@app.command("merge")
def landscape_merge(shards: list[Path] = typer.Argument(..., metavar="SHARD_DIR...",
                                                         help="the N directories of `sweep --shard I/N`"),
                    out: Path = typer.Option(..., help="new landscape directory")):
    """Join the shards of one sweep into the landscape of the whole (checked: same settings,
    every shard once and finished)."""
    from evo.landscape.shards import merge_shards
    try:
        merge_shards(shards, out, log=note)
    except user_errors() as err:
        fail(str(err))


@app.command("import")
def landscape_import(raw: Path = typer.Option(..., help="raw_results.npy"),
                     updated: Optional[Path] = typer.Option(None, help="updated_results.pkl"),
                     out: Path = typer.Option(..., help="new landscape directory"),
                     grid: str = typer.Option("3x3")):
    """Import the paper's published landscape files."""
    from evo.landscape.paper_files import import_landscape
    try:
        n = import_landscape(raw, out, updated_path=updated, grid=grid)
    except user_errors() as err:
        fail(str(err))
    typer.echo(f"imported {n:,} morphologies into {out}")


@app.command("verify")
def landscape_verify(directory: Path = typer.Option(..., "--dir", help="landscape swept with --save-controllers"),
                     sample: int = typer.Option(20, min=0, help="bodies to re-evaluate (0: all)"),
                     top: bool = typer.Option(True, help="the fittest bodies (--no-top: a seeded random sample)"),
                     seed: int = typer.Option(0, help="seed of the random sample"),
                     precision: Optional[str] = typer.Option(None, metavar="f64|f32",
                                                             help="of the re-evaluation (default: the sweep's)"),
                     arch: str = typer.Option("cpu", help="Taichi arch of the re-evaluation")):
    """Re-evaluate stored best controllers and compare with the stored fitness.

    Exit 1 when a value differs on the sweep's own arch and precision (they reproduce to the
    bit on any CPU); a sweep made on another arch or precision is compared and summarised.
    """
    from evo.landscape.verify import reevaluate_landscape
    try:
        table = reevaluate_landscape(directory, sample=sample or None, seed=seed, top=top,
                                     precision=precision, arch=arch)
    except user_errors() as err:
        fail(str(err))
    typer.echo(table.to_string(index=False, float_format=lambda v: f"{v:.17g}"))
    worst = float(table["difference"].abs().max())
    typer.echo(f"{len(table)} controllers re-evaluated; largest |difference| {worst:.3g}")
    made, now = (table.attrs["stored_arch"], table.attrs["stored_precision"]), (arch, table.attrs["precision"])
    if made != now:
        typer.echo(f"stored on {made[0]} in {made[1]}, re-evaluated on {now[0]} in {now[1]}: closed "
                   f"loops are chaotic, so values agree to the bit only on the same arch and precision; "
                   f"median |difference| {float(table['difference'].abs().median()):.3g}")
    elif worst > 0:
        raise typer.Exit(1)


@app.command("best")
def landscape_best(directory: Path = typer.Option(..., "--dir", help="landscape directory"),
                   n: int = typer.Option(5, help="how many bodies"),
                   ids_only: bool = typer.Option(False, help="print only the ids, one per line")):
    """The fittest bodies of a landscape: by T (updated_fitness) where the landscape has it."""
    from evo.landscape.records import UPDATED, best_morphologies, column_names
    if n < 1:
        fail(f"--n must be at least 1; got {n}")
    try:
        by = UPDATED if UPDATED in column_names(directory) else "best_fitness"
        best = best_morphologies(directory, n, by=by)
    except user_errors() as err:
        fail(str(err))
    if ids_only:
        typer.echo("\n".join(str(i) for i in best["morphology_id"]))
    else:
        typer.echo(best.to_string(index=False, float_format=lambda v: f"{v:.6f}"))


@app.command("export")
def landscape_export(directory: Path = typer.Option(..., "--dir", help="landscape directory"),
                     raw: Path = typer.Option(..., help="raw_results.npy to write"),
                     updated: Optional[Path] = typer.Option(None, help="updated_results.pkl")):
    """Export a landscape directory in the paper's file formats."""
    from evo.landscape.paper_files import export_landscape
    try:
        n = export_landscape(directory, raw, updated_path=updated)
    except user_errors() as err:
        fail(str(err))
    typer.echo(f"exported {n:,} morphologies to {raw}")


@app.command("update")
def landscape_update(landscape: Path = typer.Option(..., help="the swept landscape directory"),
                     runs: list[Path] = typer.Option(..., help="a `cli.py coopt` output directory (repeat)"),
                     out: Path = typer.Option(..., help="new landscape directory")):
    """Write a landscape whose fitness is raised to the best any co-optimization run observed."""
    from analysis.inputs import RecordsError
    from analysis.report import write_update
    try:
        manifest = write_update(landscape, runs, out)
    except (*user_errors(), RecordsError) as err:
        fail(str(err))
    by = ", ".join(f"{n:,} by {a}" for a, n in manifest["n_updated_by_algorithm"].items())
    typer.echo(f"updated {manifest['n_updated']:,} of {manifest['n_morphologies']:,} bodies ({by or 'none'}); "
               f"wrote {out}")


@app.command("robust")
def landscape_robust(directory: Path = typer.Option(..., "--dir", help="landscape swept with --save-controllers"),
                     out: Path = typer.Option(..., help="new landscape directory (or one to resume)"),
                     perturbations: int = typer.Option(16, min=1, help="re-runs of each controller, "
                                                       "its weights perturbed by 1e-12")):
    """Write a landscape of medians: each body's stored controller re-run under round-off
    perturbations, the median as its fitness (the swept value and the spread kept beside it).

    A swept value is the best of thousands of chaotic draws; the median says what the body's
    controller does. Resumable: rerun after a stop and it goes on from its last chunk.
    """
    from analysis.robust_landscape import write_robust_landscape
    note(f"re-running every stored controller {perturbations + 1} times ...")
    try:
        manifest = write_robust_landscape(directory, out, n=perturbations, log=note)
    except user_errors() as err:
        fail(str(err))
    if not manifest["n_chunks_written"]:
        typer.echo(f"{out}: complete already ({manifest['n_morphologies']:,} bodies)")
        return
    typer.echo(f"{manifest['n_morphologies']:,} bodies; largest |re-run - stored| of the unperturbed "
               f"controllers written now: {manifest['max_reevaluation_difference']:.3g}; wrote {out}")
