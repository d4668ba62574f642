"""The `grad` group: gradient training through the differentiable simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from commands.common import (TYPER, Precision, checked_task, fail, note, precision_option,
                             task_option, user_errors)
from voxtaichi import runtime

app = typer.Typer(**TYPER, help="Gradient training through the differentiable simulator.")


def _numbers(values, fmt: str = ".4f") -> str:
    return " ".join(format(float(v), fmt) for v in values)


_HORIZON = typer.Option(None, min=1, help="env steps per training episode (default: the task's "
                        "horizon, Walker-v0's 500)")


def _grad_config(iterations, lr, horizon, clip, open_loop, truncate, precision, task):
    from evo.trainers.gradient import GradConfig
    from voxtaichi.tasks.suite import get_task
    horizon = horizon or get_task(task).horizon
    return GradConfig(iterations=iterations, lr=lr, horizon=horizon, clip_norm=clip,
                      open_loop=open_loop, truncate=truncate, precision=precision)


@app.command("train")
def grad_train(morphology: list[int] = typer.Option(..., metavar="ID", help="morphology id (repeat for several bodies)"),
               grid: str = typer.Option("3x3"), iterations: int = typer.Option(50, min=1, help="Adam steps"),
               lr: float = typer.Option(0.01, help="Adam learning rate"),
               horizon: Optional[int] = _HORIZON, task: str = task_option(),
               clip: float = typer.Option(1.0, min=0.0, help="gradient norm limit per body (0: none)"),
               open_loop: bool = typer.Option(False, help="train action sequences, not the MLP"),
               truncate: int = typer.Option(0, min=0, help="backprop window in control steps (0: all)"),
               seed: int = typer.Option(0), precision: Precision = precision_option(),
               init_gait: bool = typer.Option(False, help="open loop: start from each body's best travelling wave"),
               out: Path = typer.Option(Path("runs/grad-train.json"), help="the training log "
                                        "(JSON: per iteration each body's fitness and gradient "
                                        "norm, the best controllers)")):
    """Train controllers by gradient ascent through the physics.

    Adam on each body's episode fitness, backpropagated through the physics; prints the
    fitness of every iteration.
    """
    import numpy as np

    from evo import store
    from evo.trainers.gradient import EXPLODING_NORM, exploding, gait_start, train_gradient
    from voxtaichi.morphology import bodies_from_ids

    warned = set()

    def log(m):
        typer.echo(f"iteration {m['iteration']:4d}  fitness {_numbers(m['fitness'], '8.4f')}"
                   f"  |grad| {_numbers(m['grad_norm'], '.2e')}  ({m['seconds']:.0f} s)")
        for i in sorted(set(np.flatnonzero(exploding(m["grad_norm"]))) - warned):
            warned.add(i)
            note(f"warning: morphology {morphology[i]}: gradient norm {m['grad_norm'][i]:.1e} "
                 f"(> {EXPLODING_NORM:.0e}) at iteration {m['iteration']}: the episode's contact "
                 "dynamics are chaotic, so the clipped step says little (docs/gradients.md, "
                 "'Why: exploding gradients'); a shorter --horizon or --truncate 20 helps")
    try:
        if init_gait and not open_loop:
            raise ValueError("--init-gait starts open-loop training: add --open-loop")
        task = checked_task(task)
        bodies = bodies_from_ids(np.array(morphology), grid)
        config = _grad_config(iterations, lr, horizon, clip, open_loop, truncate, precision.value, task)
        start = None
        if init_gait:
            start, gait_fitness = gait_start(bodies, config.horizon, precision.value, task=task)
            typer.echo(f"starting from the best travelling waves (full-episode fitness "
                       f"{_numbers(gait_fitness)})")
        note(f"running the first iteration ({runtime.compile_note('differentiable')}) ...")
        result = train_gradient(bodies, morphology, seed=seed, config=config, init_params=start,
                                callback=log, task=task)
    except user_errors() as err:
        fail(str(err))
    typer.echo(f"best fitness {_numbers(result.best_fitness)}")
    out.parent.mkdir(parents=True, exist_ok=True)
    store.write_json_atomic(out, result.to_dict())
    typer.echo(f"wrote {out}")


@app.command("compare")
def grad_compare(morphology: list[int] = typer.Option(..., metavar="ID", help="morphology id (repeat for several bodies)"),
                 grid: str = typer.Option("3x3"),
                 generations: int = typer.Option(5, min=1, help="AFPO generations, the initial "
                                                 "population included (sets the budget)"),
                 pop: int = typer.Option(8, min=2, help="AFPO population per body"),
                 lr: float = typer.Option(0.01, min=0.0, help="Adam learning rate"),
                 horizon: Optional[int] = _HORIZON, task: str = task_option(),
                 clip: float = typer.Option(1.0, min=0.0, help="gradient norm limit per body (0: none)"),
                 open_loop: bool = typer.Option(False, help="train action sequences, not the MLP"),
                 truncate: int = typer.Option(0, min=0, help="backprop window in control steps (0: all)"),
                 seed: int = typer.Option(0, help="seeds both trainers"),
                 precision: Precision = precision_option(),
                 max_iterations: Optional[int] = typer.Option(
                     None, help="cap on gradient iterations (default: 4 x AFPO's episodes per body)"),
                 log_every: int = typer.Option(10, min=1, help="print progress every this many generations/iterations"),
                 out: Path = typer.Option(Path("runs/grad-compare"))):
    """Compare gradient training with AFPO at equal env steps.

    Both train each body with the same simulated env steps; writes compare.json and
    compare.png (best fitness against simulated env steps).
    """
    import numpy as np

    from evo.trainers.afpo import AFPOConfig
    from analysis.grad_summary import plot_compare
    from evo import store
    from evo.grad_compare import compare
    from voxtaichi.morphology import bodies_from_ids

    def log(kind, m):
        step = m["generation"] if kind == "afpo" else m["iteration"]
        if step % max(log_every, 1) == 0:
            best = m["best_fitness"] if kind == "afpo" else m["fitness"]
            label = "AFPO generation" if kind == "afpo" else "gradient iteration"
            typer.echo(f"{label} {step:4d}  {'best' if kind == 'afpo' else 'fitness'} "
                       f"{_numbers(best, '8.4f')}")
    try:
        note(f"AFPO first, then gradient training ({runtime.compile_note()}; "
             f"{runtime.compile_note('differentiable')}) ...")
        task = checked_task(task)
        report = compare(bodies_from_ids(np.array(morphology), grid), morphology, seed=seed,
                         afpo=AFPOConfig(pop_size=pop, generations=generations),
                         grad=_grad_config(0, lr, horizon, clip, open_loop, truncate,
                                           precision.value, task),
                         max_iterations=max_iterations, callback=log, task=task)
    except user_errors() as err:
        fail(str(err))
    for row in report["bodies"]:
        typer.echo(f"id {row['morphology_id']}: AFPO {row['afpo_best']:.4f}, gradient {row['grad_best']:.4f} "
                   f"(re-evaluated {row['grad_best_reevaluated']:.4f}; {row['afpo']['env_steps'][-1]:,} / "
                   f"{row['grad']['env_steps'][-1]:,} env steps)")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "compare.json"
    store.write_json_atomic(path, report)
    plot_compare(report, out / "compare.png")
    typer.echo(f"wrote {path} and {out / 'compare.png'}")


@app.command("summary")
def grad_summary(compare_dirs: list[Path] = typer.Option(..., "--compare", metavar="DIR", help="a grad compare output directory (repeat)"),
                 landscape: Optional[Path] = typer.Option(None, help="a sweep of the same bodies at a larger AFPO budget"),
                 screen_csv: Optional[Path] = typer.Option(None, "--screen", help="`python cli.py screen --out` CSV"),
                 out: Path = typer.Option(Path("runs/grad-summary.png"), help="figure; the table goes next to it (.csv)")):
    """Tabulate and plot several `grad compare` runs.

    Final fitness of every method per body (table) and best fitness against env steps (figure).
    """
    import pandas as pd

    from analysis.grad_summary import afpo_curves, load_compare, plot_budget_curves, summary_table
    try:
        reports = [load_compare(d) for d in compare_dirs]
        ids = [row["morphology_id"] for row in reports[0]["bodies"]]
        long_afpo, long_label = None, ""
        if landscape is not None:
            long_afpo = afpo_curves(landscape, ids)
            generations = len(next(iter(long_afpo.values()))[1])
            long_label = f"AFPO, {generations} generations"
        screen_table = pd.read_csv(screen_csv) if screen_csv is not None else None
        table = summary_table(reports, long_afpo, long_label, screen_table)
    except (*user_errors(), KeyError) as err:
        fail(str(err))
    wide = table.pivot_table(index=["morphology_id", "body"], columns="method", values="fitness", sort=False)
    steps = table.groupby("method", sort=False).env_steps.max()
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        typer.echo(wide.round(4).to_string())
    typer.echo("env steps per body: " + "; ".join(f"{m}: {s:,}" for m, s in steps.items()))
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_budget_curves(reports, out, long_afpo, long_label, screen_table)
    table.to_csv(out.with_suffix(".csv"), index=False)
    typer.echo(f"wrote {out} and {out.with_suffix('.csv')}")
