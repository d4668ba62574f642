"""The `coopt` group: the three co-optimizers (AFPO, MIP, MAP-Elites) and the morphology-only
and control-only treatments."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from commands.common import (RAY_NOTE, Arch, Precision, address_option, arch_option,
                             checkpoint_seconds_option, fail, grid_option, long_run,
                             note, precision_option, records_task, user_errors)
from evo.coopt.algorithms import ALGORITHMS  # names and defaults (no Taichi, no torch)

app = typer.Typer(no_args_is_help=True, help="Brain-body co-optimization (AFPO, MIP, "
                  "MAP-Elites) and the morphology-only and control-only treatments; every "
                  "selection is recorded (docs/coopt.md).")


def _spec(algorithm: str):
    return ALGORITHMS[algorithm]


def _runs_option(algorithm: str):
    return typer.Option(None, help=f"runs 0..N-1 (default {_spec(algorithm).n_runs:,})")


def _generations_option(algorithm: str):
    return typer.Option(None, min=1, help=f"generations, the initial population included, as "
                        f"sweep counts them (default {_spec(algorithm).generations:,}): the records "
                        "hold generations 0..N-1, 0 the initial one")


def _pop_option(algorithm: str):
    what = "initial individuals" if _spec(algorithm).archive else "population"
    return typer.Option(None, help=f"{what} (default {_spec(algorithm).pop_size})")


_RUN_IDS = typer.Option(None, help="comma-separated run indices, instead of --runs")
_GRID = grid_option()
_TASK = typer.Option(None, help="the task, by EvoGym's name (docs/tasks.md; default Walker-v0, or "
                     "the task of --landscape)")
_SEED = typer.Option(0, help="run r draws from the seed sequence (seed, r)")
_OUT = typer.Option(None, help="records directory (default runs/coopt-ALGORITHM)")
_EXECUTOR = typer.Option("local", help="local, or ray (splits each generation's batch over "
                         f"workers; {RAY_NOTE})")
_ADDRESS = address_option()
_CHECKPOINT = typer.Option(100, min=1, help="generations between stored chunks and checkpoints")
_CHECKPOINT_SECONDS = checkpoint_seconds_option()
_INJECTION = typer.Option(1, min=0, help="random individuals added each generation")
_EXTEND = typer.Option(False, help="run the runs stored in --out on to a larger --generations "
                                   "(records as if run that long from the start)")
_LEARNING = typer.Option(None, metavar="METHOD:K", help="lifetime learning before selection: "
                         "each learner's controller trained on its body by es:K (K inner PGPE "
                         "generations), afpo:K (K generations of the paper's trainer, starting "
                         "from mutants of the controller) or grad:K (K Adam steps through the "
                         "differentiable simulator) (docs/learning.md)")
_INHERITANCE = typer.Option("lamarckian", help="lamarckian (the learned controller is inherited) "
                            "or baldwinian (only the learned fitness counts)")
_LEARN_ON = typer.Option("body,random", help="who learns, by how they were made: body, brain, "
                         "random (random includes the initial population)")
_LEARNING_POP = typer.Option(10, help="es: samples per inner generation (even); afpo: population")
_LEARNING_LR = typer.Option(0.01, help="grad: Adam's learning rate")
_BUDGET = typer.Option(None, min=1, help="stop each run before the generation that would take its "
                       "episodes (learning included) past this; --generations then only caps it")


def _coopt(algorithm: str, options: dict) -> None:
    """Builds the configuration from a coopt command's options and runs it."""
    from evo.coopt.algorithms import CooptConfig
    from evo.coopt.driver import run_coopt
    options = dict(options)
    out = options.pop("out") or Path(f"runs/coopt-{algorithm}")
    options["task"] = _task(options.get("task"), options.pop("task_of", None) or options.get("landscape"))
    executor, address = options.pop("executor"), options.pop("address")
    run_ids = options.pop("run_ids")
    checkpoint_seconds, extend = options.pop("checkpoint_seconds"), options.pop("extend")
    learning = options.pop("learning", None)
    learning_options = {k: options.pop(k) for k in ("inheritance", "learn_on", "learning_pop",
                                                     "learning_lr") if k in options}
    for name in ("precision", "arch"):                   # enum choices to their names
        if name in options:
            options[name] = getattr(options[name], "value", options[name])
    try:
        if run_ids is not None:
            tokens = [t.strip() for t in run_ids.split(",")]
            if not all(t.isdigit() for t in tokens):
                raise ValueError(f"--run-ids must be comma-separated run indices, got {run_ids!r}")
            run_ids = tuple(int(t) for t in tokens)
        if learning is not None:
            from evo.coopt.learning import Learning
            options["learning"] = Learning.parse(
                learning, inheritance=learning_options["inheritance"],
                learn_on=tuple(t.strip() for t in learning_options["learn_on"].split(",") if t.strip()),
                pop_size=learning_options["learning_pop"], lr=learning_options["learning_lr"])
        config = CooptConfig(algorithm=algorithm, n_runs=options.pop("runs"), run_ids=run_ids,
                             pop_size=options.pop("pop"), **options)
    except user_errors() as err:
        fail(str(err))
    with long_run():
        run_coopt(config, out, executor=executor, address=address,
                  checkpoint_seconds=checkpoint_seconds, extend=extend)


def _task(task: Optional[str], landscape) -> str:
    """The task asked for, else the landscape's (a treatment reading one), else Walker-v0."""
    if task is not None or landscape is None:
        return task or "Walker-v0"
    try:
        return records_task(landscape)
    except user_errors() as err:
        fail(str(err))


def _co_optimizer_command(algorithm: str, summary: str) -> None:
    """Registers `coopt ALGORITHM` for one of the three co-optimizers (the same options)."""
    def command(runs: Optional[int] = _runs_option(algorithm), run_ids: Optional[str] = _RUN_IDS,
                generations: Optional[int] = _generations_option(algorithm),
                pop: Optional[int] = _pop_option(algorithm),
                grid: str = _GRID, task: Optional[str] = _TASK, seed: int = _SEED,
                out: Optional[Path] = _OUT,
                precision: Precision = precision_option(), arch: Arch = arch_option(),
                executor: str = _EXECUTOR,
                address: Optional[str] = _ADDRESS, checkpoint_every: int = _CHECKPOINT,
                checkpoint_seconds: float = _CHECKPOINT_SECONDS,
                random_injection: int = _INJECTION, extend: bool = _EXTEND,
                learning: Optional[str] = _LEARNING, inheritance: str = _INHERITANCE,
                learn_on: str = _LEARN_ON, learning_pop: int = _LEARNING_POP,
                learning_lr: float = _LEARNING_LR,
                budget_episodes: Optional[int] = _BUDGET):
        options = dict(locals())
        del options["algorithm"]  # the closure's variable, not an option
        _coopt(algorithm, options)
    command.__doc__ = summary
    app.command(algorithm)(command)


for _algorithm, _spec_of in ALGORITHMS.items():
    if _spec_of.co_optimizes:
        _co_optimizer_command(_algorithm, _spec_of.summary)


@app.command("morph-only")
def coopt_morph_only(landscape: Path = typer.Option(..., help="landscape directory (cli.py sweep)"),
                     updated: bool = typer.Option(False, help="use its updated fitness values"),
                     runs: Optional[int] = _runs_option("morph-only"), run_ids: Optional[str] = _RUN_IDS,
                     generations: Optional[int] = _generations_option("morph-only"),
                     pop: Optional[int] = _pop_option("morph-only"),
                     grid: str = _GRID, task: Optional[str] = _TASK, seed: int = _SEED,
                     out: Optional[Path] = _OUT,
                     checkpoint_every: int = _CHECKPOINT,
                     checkpoint_seconds: float = _CHECKPOINT_SECONDS,
                     random_injection: int = _INJECTION, extend: bool = _EXTEND):
    """AFPO over bodies alone, fitness read from a landscape (no simulation: seconds)."""
    _coopt("morph-only", {**locals(), "executor": "local", "address": None})


@app.command("control-only")
def coopt_control_only(morphology: Optional[int] = typer.Option(None, min=0, help="id of the fixed body"),
                       landscape: Optional[Path] = typer.Option(None, help="instead of --morphology: "
                                                                "the body ranked --rank in this landscape"),
                       rank: int = typer.Option(1, min=1, help="rank in --landscape (1: its best body; "
                                                "an updated landscape ranks by T)"),
                       runs: Optional[int] = _runs_option("control-only"), run_ids: Optional[str] = _RUN_IDS,
                       generations: Optional[int] = _generations_option("control-only"),
                       pop: Optional[int] = _pop_option("control-only"),
                       grid: str = _GRID, task: Optional[str] = _TASK, seed: int = _SEED,
                       out: Optional[Path] = _OUT,
                       precision: Precision = precision_option(), arch: Arch = arch_option(),
                       executor: str = _EXECUTOR, address: Optional[str] = _ADDRESS,
                       checkpoint_every: int = _CHECKPOINT,
                       checkpoint_seconds: float = _CHECKPOINT_SECONDS,
                       random_injection: int = _INJECTION, extend: bool = _EXTEND):
    """AFPO of controllers for one fixed body (brain mutations only).

    The body: --morphology ID, or --landscape DIR --rank R (as the study runs control-only on
    the five best bodies of its updated landscape).
    """
    options = dict(locals())
    landscape, rank = options.pop("landscape"), options.pop("rank")
    options["task_of"] = landscape
    if (morphology is None) == (landscape is None):
        fail("give --morphology ID or --landscape DIR (with --rank), not both or neither")
    if landscape is not None:
        from evo.landscape.records import best_morphologies, read_manifest
        try:
            by = "updated_fitness" if (read_manifest(landscape) or {}).get("updated") else "best_fitness"
            best = best_morphologies(landscape, rank, by=by)
        except user_errors() as err:
            fail(str(err))
        if len(best) < rank:
            fail(f"{landscape} holds {len(best)} bodies; there is no rank {rank}")
        options["morphology"] = int(best["morphology_id"].iloc[rank - 1])
        note(f"control-only on morphology {options['morphology']}, rank {rank} of {landscape} by {by}")
    _coopt("control-only", options)
