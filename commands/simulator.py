"""The simulator-facing commands: `space count`, `simulate`, `bench`, `screen`, `render`,
`draw` (cli.py registers the top-level ones in the order `--help` lists them)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from commands.common import (TYPER, Arch, Precision, arch_option, checked_task, fail,
                             ids_from_file, note, precision_option, records_task, task_option,
                             user_errors)
from voxtaichi import runtime
from voxtaichi.runtime import PRECISION_NAMES, THREADS_ENV
from voxtaichi.tasks.walker import ACTION_REPEAT, CONTROL_PENALTY

space_app = typer.Typer(**TYPER, help="The morphology space of a grid.")


def _int_list(text: str, option: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(","))
    except ValueError:
        fail(f"{option} must be comma-separated integers, e.g. 1,64,1024; got {text!r}")


@space_app.command("count")
def space_count(grid: str = typer.Option("3x3", help="grid as ROWSxCOLS")):
    """Count the viable morphologies of a grid.

    Viable: 4-connected voxels with at least 3 actuators.
    """
    import time

    from voxtaichi.morphology import enumerate_viable, parse_grid
    try:
        shape = parse_grid(grid)
    except ValueError as err:
        fail(str(err))
    start = time.perf_counter()
    ids = enumerate_viable(shape)
    typer.echo(f"{len(ids):,} viable {grid} morphologies (enumerated in "
               f"{time.perf_counter() - start:.2f} s)")


def simulate(body: str = typer.Option("3,3,3/3,0,3/3,0,3", help="rows separated by '/', "
                                      "material codes by ','"),
             steps: Optional[int] = typer.Option(None, min=1, help="env steps (default: the "
                                                 "task's horizon, Walker-v0's 500)"),
             period: int = typer.Option(4, min=1, help="control steps per gait cycle"),
             task: str = task_option(),
             precision: Precision = precision_option(), arch: Arch = arch_option()):
    """Run one episode (Walker-v0 by default) with a default open-loop gait.

    Prints the fitness and, on Walker-v0, the distance walked.

    The gait: actuators oscillate between 0.6 and 1.6 with a phase that advances by a quarter
    cycle per column, a travelling wave that makes most walkers move forward.

    The fitness is the distance the centre of mass walked (simulation units: 1.0 is 10 voxels),
    minus 0.05 per control step (5 env steps), plus 1 on passing the goal line, minus 3 when the
    simulation goes unstable. Standing still for 500 env steps scores -5.0; a robot that walks
    scores -5.0 plus its distance.
    """
    import voxtaichi
    from voxtaichi.gaits import travelling_wave
    from voxtaichi.morphology import parse_body
    from voxtaichi.tasks.suite import get_task
    from voxtaichi.tasks.walker import fitness_terms
    task = get_task(checked_task(task))
    steps = steps or task.horizon
    try:
        grid = parse_body(body)
        actions = travelling_wave(grid.shape, -(-steps // ACTION_REPEAT), period)
        note(f"simulating ({runtime.compile_note()}) ...")
        out = voxtaichi.rollout_open_loop(grid[None], actions[None], max_env_steps=steps,
                                          precision=precision.value, arch=arch.value, task=task)
    except user_errors() as err:
        fail(str(err))
    if task.name != "Walker-v0":
        last = int(out["env_steps"][0])
        ended = {-1: "time limit"}.get(int(out["done_at"][0]), f"terminated at env step {last}")
        rewards = float(np.nansum(out["rewards"][0]))
        penalty = CONTROL_PENALTY * -(-last // ACTION_REPEAT)
        typer.echo(f"body {body} on {task.name}: fitness {out['fitness'][0]:.4f} ({last} env "
                   f"steps, {ended})")
        typer.echo(f"fitness = the task's rewards {rewards:.4f} - control penalty {penalty:.4f} "
                   f"({CONTROL_PENALTY} x {-(-last // ACTION_REPEAT)} control steps)")
        return
    terms = {k: v[0] for k, v in fitness_terms(out["positions"], out["env_steps"],
                                               out["done_at"]).items()}
    last = int(out["env_steps"][0])
    ended = {-1: "time limit"}.get(int(out["done_at"][0]), f"terminated at env step {last}")
    bonus = (f" + goal bonus {terms['goal_bonus']:.4f}" if terms["goal_bonus"] else "") + \
            (f" - instability penalty {terms['unstable_penalty']:.4f}"
             if terms["unstable_penalty"] else "")
    typer.echo(f"body {body}: fitness {out['fitness'][0]:.4f}, distance "
               f"{terms['distance']:.4f} ({last} env steps, {ended})")
    typer.echo(f"fitness = distance walked {terms['distance']:.4f} - control penalty "
               f"{terms['control_penalty']:.4f} ({CONTROL_PENALTY} x {terms['control_steps']} "
               f"control steps){bonus}; standing still scores "
               f"{-CONTROL_PENALTY * -(-steps // ACTION_REPEAT):.2f}")


def bench(sizes: str = typer.Option("1,64,1024,8192", help="comma-separated batch sizes"),
          precisions: str = typer.Option(",".join(PRECISION_NAMES), help="comma-separated, of "
                                         + ", ".join(PRECISION_NAMES)),
          control_steps: int = typer.Option(100, min=1, help="control steps per episode"),
          arch: Arch = arch_option(),
          threads: int = typer.Option(0, min=0, help="Taichi CPU threads (0: all)"),
          grid: str = typer.Option("3x3", help="body grid RxC up to 10x10 (beyond 3x3 the bodies "
                                   "are drawn as EvoGym's sample_robot draws them)"),
          task: str = task_option()):
    """Measure simulator throughput on full open-loop episodes.

    Prints robot-env-steps/s (wall and per CPU second) and points simulated per CPU second of
    random bodies for every batch size and precision, and the per-core ratio to EvoGym.
    """
    from voxtaichi import throughput
    from voxtaichi.morphology import MAX_BODY_SIDE, parse_grid
    try:
        sizes_, precisions_ = _int_list(sizes, "--sizes"), tuple(precisions.split(","))
        grid_ = parse_grid(grid, MAX_BODY_SIDE)
        throughput.check(sizes_, precisions_, control_steps, arch.value)
    except ValueError as err:
        fail(str(err))
    if threads:
        os.environ[THREADS_ENV] = str(threads)
    task = checked_task(task)
    try:
        rows = throughput.run(sizes_, precisions_, control_steps, arch=arch.value, grid=grid_,
                              log=lambda line: (note if "warming up" in line else typer.echo)(line),
                              task=task)
    except user_errors() as err:
        fail(str(err))
    throughput.print_evogym_ratio(rows, log=typer.echo)


def screen(grid: str = typer.Option("3x3"),
           task: str = task_option(),
           ids: Optional[Path] = typer.Option(None, help="text or .npy file of morphology ids"),
           sample: Optional[int] = typer.Option(None, min=0, help="random sample of this many ids "
                                                "(0: all; default 1,000, or every id of --ids)"),
           seed: int = typer.Option(0, help="seeds the sample"),
           top: int = typer.Option(15, min=0, help="print this many best bodies"),
           batch_size: int = typer.Option(1024, min=1), precision: Precision = precision_option(),
           arch: Arch = arch_option(),
           perturbations: int = typer.Option(0, min=0, help="also re-run each body's best gait "
                                             "under this many round-off perturbations (1e-12) of "
                                             "its actions: their median (robust_fitness) and range"),
           out: Optional[Path] = typer.Option(None, help="write every body's result here (CSV)")):
    """Rank bodies by their best of 12 open-loop gaits.

    No training: each body's fitness is its best over 12 travelling-wave gaits.

    A cheap proxy of morphological potential (minutes for 1,000 bodies on a laptop), e.g. to
    pick promising bodies for `grad compare` when no landscape has been swept.
    """
    from evo.landscape.sweep import SweepConfig, select_ids
    from voxtaichi.gaits import perturbed_gaits, rank_screen, screen_gaits
    from voxtaichi.morphology import bodies_from_ids
    try:
        if sample is None:
            sample = 0 if ids is not None else 1000
        config = SweepConfig(grid=grid, seed=seed, ids=ids_from_file(ids, grid), sample=sample or None)
        chosen = select_ids(config)
        bodies = bodies_from_ids(chosen, config.grid)
        task = checked_task(task)
        note(f"screening ({runtime.compile_note()}) ...")
        result = screen_gaits(bodies, batch_size=batch_size, precision=precision.value,
                              arch=arch.value, progress=True, task=task)
        robust = None
        if perturbations:
            note(f"re-running each body's best gait under {perturbations} perturbations ...")
            robust = perturbed_gaits(bodies, result["gait"], perturbations, batch_size=batch_size,
                                     precision=precision.value, arch=arch.value, task=task)
    except user_errors() as err:
        fail(str(err))
    table = rank_screen(chosen, bodies, result, perturbed_fitness=robust)
    if top:
        typer.echo(table.head(top).to_string(index_names=False))
    typer.echo(f"{len(table):,} bodies: median best-gait fitness {table.fitness.median():.4f}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        table.insert(0, "task", task)     # what `analyze compare` reads it as
        table.to_csv(out)
        typer.echo(f"wrote {out}")


def render(body: Optional[str] = typer.Option(None, help="rows separated by '/', material "
                                              "codes by ',' (default 3,3,3/3,0,3/3,0,3, or "
                                              "the body of --morphology or --coopt)"),
           weights: Optional[Path] = typer.Option(None, help=".npy file of MLP weights (1417 "
                                                  "for 3x3) for --body or --morphology; "
                                                  "default: the open-loop gait"),
           landscape: Optional[Path] = typer.Option(None, help="sweep directory holding the "
                                                    "controller of --morphology"),
           morphology: Optional[int] = typer.Option(None, min=0, help="morphology id (its "
                                                    "controller from --landscape or --weights)"),
           grid: str = typer.Option("3x3", help="grid of --morphology without --landscape"),
           coopt: Optional[Path] = typer.Option(None, help="co-optimization records: render the "
                                                "champion of --run"),
           run: int = typer.Option(0, min=0, help="run of --coopt"),
           out: Path = typer.Option(Path("runs/walk.gif"), help="output .gif or .mp4"),
           steps: Optional[int] = typer.Option(None, min=1, help="env steps (default: the task's "
                                               "horizon, Walker-v0's 500)"),
           task: Optional[str] = typer.Option(None, help="the task, by EvoGym's name (default "
                                              "Walker-v0, or that of --landscape / --coopt)"),
           stride: int = typer.Option(2, min=1, help="draw every STRIDE-th env step"),
           fps: float = typer.Option(25.0, min=0.1, help="frames per second"),
           width: int = typer.Option(480, min=16, help="frame width in pixels"),
           height: int = typer.Option(240, min=16, help="frame height in pixels"),
           voxel_px: int = typer.Option(24, min=1, help="pixels per voxel"),
           follow: bool = typer.Option(True, help="camera follows the robot"),
           period: int = typer.Option(4, min=1, help="control steps per cycle of the open-loop gait"),
           precision: Precision = precision_option(), arch: Arch = arch_option()):
    """Render one episode, in its task's world, to a GIF or MP4.

    The controller: a landscape's (--landscape --morphology), a co-optimization run's champion
    (--coopt --run), a weights file (--weights, for --body or --morphology), or the open-loop
    gait. MP4 needs imageio-ffmpeg.
    """
    from evo.coopt.records import read_champion
    from evo.landscape.records import read_controller
    from voxtaichi.morphology import body_from_id, format_body, parse_body, parse_grid
    from voxtaichi.render import FrameConfig, MissingEncoderError, load_weights, render_walk
    try:
        sources = [name for name, given in (("--landscape", landscape), ("--coopt", coopt),
                                            ("--weights", weights)) if given is not None]
        if len(sources) > 1:
            raise ValueError(f"give one controller source, not {' and '.join(sources)}")
        if landscape is not None and morphology is None:
            raise ValueError("--landscape needs --morphology (the body whose controller to render)")
        if coopt is not None and morphology is not None:
            raise ValueError("--coopt renders its run's champion: leave out --morphology")
        controller, own = None, None
        task = _records_task(task, landscape, coopt)
        if landscape is not None:
            grid_text, controller = read_controller(landscape, morphology)
            own = body_from_id(morphology, parse_grid(grid_text))
        elif coopt is not None:
            grid_text, champion, controller, fitness = read_champion(coopt, run)
            own = body_from_id(champion, parse_grid(grid_text))
            note(f"run {run}'s champion: morphology {champion} ({format_body(own)}), recorded "
                 f"fitness {fitness:.4f}")
        elif morphology is not None:
            own = body_from_id(morphology, parse_grid(grid))
        if own is not None and body is not None and format_body(parse_body(body)) != format_body(own):
            raise ValueError(f"--body {body} is not that morphology ({format_body(own)})")
        grid_body = own if own is not None else parse_body(body or "3,3,3/3,0,3/3,0,3")
        if weights is not None:
            controller = load_weights(weights, grid_body.shape, task)
        config = FrameConfig(width=width, height=height, voxel_px=voxel_px, follow=follow)
        result = render_walk(grid_body, out, controller, max_env_steps=steps, stride=stride,
                             fps=fps, config=config, period=period, precision=precision.value,
                             arch=arch.value, task=task)
    except user_errors() + (MissingEncoderError,) as err:
        fail(str(err))
    ended = ("time limit" if result["done_at"] < 0
             else f"terminated at env step {result['done_at']}")
    typer.echo(f"wrote {result['path']}: {result['n_frames']} frames, fitness "
               f"{result['fitness']:.4f} ({result['env_steps']} env steps, {ended}); simulated "
               f"in {result['sim_seconds']:.1f} s, rendered in {result['render_seconds']:.1f} s")


def _records_task(task: Optional[str], landscape, coopt) -> str:
    """The task asked for; else that of the records rendered from; else Walker-v0. Records of
    another task than the one asked for are refused."""
    stored = records_task(landscape, coopt)
    if task is not None and stored is not None and checked_task(task) != stored:
        raise ValueError(f"the records ran {stored}, not {task}")
    return checked_task(task or stored or "Walker-v0")


def draw(body: Optional[list[str]] = typer.Option(None, metavar="BODY", help="a body (repeat for several)"),
         ids: Optional[str] = typer.Option(None, help="comma-separated morphology ids"),
         grid: str = typer.Option("3x3", help="grid of --ids"),
         landscape: Optional[Path] = typer.Option(None, help="draw the --top best bodies of "
                                                  "this landscape directory"),
         top: int = typer.Option(10, min=1, help="how many of the landscape's best bodies"),
         coopt: Optional[Path] = typer.Option(None, help="co-optimization records: draw the bodies "
                                              "of --run's champion lineage, oldest first"),
         run: int = typer.Option(0, min=0, help="run of --coopt"),
         out: Path = typer.Option(Path("runs/bodies.png"), help="output image (.png)"),
         cols: Optional[int] = typer.Option(None, min=1, help="bodies per row"),
         cell_px: int = typer.Option(20, min=1, help="pixels per voxel"),
         labels: bool = typer.Option(True, help="write ids (and fitness) under the bodies")):
    """Draw bodies as small coloured grids.

    Rigid black, soft grey, horizontal actuators orange, vertical ones blue.
    """
    from voxtaichi.morphology import body_from_id, morphology_id, parse_body, parse_grid
    from voxtaichi.render import draw_bodies, save_image
    try:
        grids, names = [], []
        for text in body or []:
            grids.append(parse_body(text, min_actuators=0))
            names.append(str(morphology_id(grids[-1])))
        if ids:
            import numpy as np

            from evo.landscape.id_lists import check_viable

            shape = parse_grid(grid)
            tokens = [token.strip() for token in ids.split(",")]
            bad = next((token for token in tokens if not token.isdigit()), None)
            if bad is not None:
                raise ValueError(f"invalid morphology id {bad!r} in --ids")
            check_viable(np.array([int(t) for t in tokens], np.int64), f"{shape[0]}x{shape[1]}")
            for token in tokens:
                grids.append(body_from_id(int(token), shape))
                names.append(token)
        if landscape is not None:
            from evo.landscape.records import best_morphologies
            best = best_morphologies(landscape, top)
            for mid, g, fit in zip(best["morphology_id"], best["grid"], best["best_fitness"]):
                grids.append(body_from_id(int(mid), parse_grid(g)))
                names.append(f"{mid}\n{fit:.3f}")
        if coopt is not None:
            from evo.coopt.records import lineage_bodies
            shape, trail = lineage_bodies(coopt, run)
            for mid, generation in trail:
                grids.append(body_from_id(mid, shape))
                names.append(f"{mid}\ngen {generation}")
            first = trail[0][1]
            note(f"run {run}'s champion descends through {len(trail)} bodies from " + (
                 "the initial population" if first == 0 else
                 f"a random newcomer of generation {first} (each generation adds random "
                 "individuals, and a lineage starts at one that has no parent)"))
        if not grids:
            raise ValueError("nothing to draw: give --body, --ids, --landscape or --coopt")
        image = draw_bodies(grids, n_cols=cols, cell_px=cell_px,
                            labels=names if labels else None)
        save_image(image, out)
    except user_errors() as err:
        fail(str(err))
    typer.echo(f"wrote {out}: {len(grids)} bodies, {image.shape[1]}x{image.shape[0]} px")
