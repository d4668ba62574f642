"""voxtaichi command line: a thin layer over the voxtaichi, evo and analysis packages.

Run `python cli.py --help`; every command has its own `--help`.
"""

from __future__ import annotations

import contextlib
import enum
import os
import shlex
import sys
from pathlib import Path
from typing import Optional

import typer

from voxtaichi.runtime import ARCH_NAMES, PRECISION_NAMES, THREADS_ENV
from voxtaichi.tasks.walker import ACTION_REPEAT, CONTROL_PENALTY, MAX_ENV_STEPS

# Plain help: paragraphs re-wrapped to the terminal, no type placeholders such as <bool>.
TYPER = dict(no_args_is_help=True, rich_markup_mode=None)
app = typer.Typer(add_completion=False, **TYPER,
                  help="EvoGym-faithful soft-robot simulation, the landscape sweep and gradient "
                       "training (python cli.py COMMAND --help).")
space_app = typer.Typer(**TYPER, help="The morphology space of a grid.")
landscape_app = typer.Typer(**TYPER, help="Landscape directories: import, export, verify, best, update.")
app.add_typer(space_app, name="space")
app.add_typer(landscape_app, name="landscape")

Precision = enum.Enum("Precision", {name: name for name in PRECISION_NAMES}, type=str)
Arch = enum.Enum("Arch", {name: name for name in ARCH_NAMES}, type=str)
Executor = enum.Enum("Executor", {name: name for name in ("local", "ray")}, type=str)


def _precision_option():
    return typer.Option(Precision.f64.value, help="float precision (f64: EvoGym parity)")


def _arch_option():
    return typer.Option(Arch.cpu.value, help="Taichi backend")


def _fail(message: str):
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def _note(message: str):
    """Progress on stderr (stdout carries the results)."""
    typer.echo(message, err=True)


def _int_list(text: str, option: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(","))
    except ValueError:
        _fail(f"{option} must be comma-separated integers, e.g. 1,64,1024; got {text!r}")


def _user_errors():
    """Exceptions that are the user's input, reported as one line instead of a traceback."""
    from evo.locking import DirectoryLockedError
    from evo.records import LandscapeFileError
    from evo.store import RecordFileError, RecordWriteError
    from evo.sweep import SweepConfigError
    from voxtaichi.morphology import InvalidBodyError
    return (InvalidBodyError, SweepConfigError, LandscapeFileError, RecordFileError,
            RecordWriteError, DirectoryLockedError, ValueError, FileNotFoundError,
            FileExistsError, NotADirectoryError)


@contextlib.contextmanager
def _long_run():
    """Around a sweep or co-optimization: a user error is one line; a stop (Ctrl-C), after the
    run's own line on what it kept, shows the command that resumes it and exits 130."""
    try:
        yield
    except _user_errors() as err:
        _fail(str(err))
    except KeyboardInterrupt:
        _note(f"Resume with the same command:\n  {shlex.join(['python', *sys.argv])}")
        raise typer.Exit(130)


def _checkpoint_seconds_option():
    return typer.Option(300.0, min=0, help="seconds of work between checkpoints, so that a kill "
                        "loses at most that much (0: no time-based checkpoints)")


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
        _fail(str(err))
    start = time.perf_counter()
    ids = enumerate_viable(shape)
    typer.echo(f"{len(ids):,} viable {grid} morphologies (enumerated in "
               f"{time.perf_counter() - start:.2f} s)")


@app.command()
def simulate(body: str = typer.Option("3,3,3/3,0,3/3,0,3", help="rows separated by '/', "
                                      "material codes by ','"),
             steps: int = typer.Option(MAX_ENV_STEPS, min=1, help="env steps"),
             period: int = typer.Option(4, min=1, help="control steps per gait cycle"),
             precision: Precision = _precision_option(), arch: Arch = _arch_option()):
    """Run one Walker-v0 episode with a default open-loop gait.

    Prints the fitness and the distance walked.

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
    from voxtaichi.tasks.walker import fitness_terms
    try:
        grid = parse_body(body)
        actions = travelling_wave(grid.shape, -(-steps // ACTION_REPEAT), period)
        _note("simulating (the first run compiles the simulator's kernels: about 30 s on 2 cores, "
              "then cached on disk) ...")
        out = voxtaichi.rollout_open_loop(grid[None], actions[None], max_env_steps=steps,
                                          precision=precision.value, arch=arch.value)
    except _user_errors() as err:
        _fail(str(err))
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


@app.command()
def bench(sizes: str = typer.Option("1,64,1024,8192", help="comma-separated batch sizes"),
          precisions: str = typer.Option(",".join(PRECISION_NAMES), help="comma-separated, of "
                                         + ", ".join(PRECISION_NAMES)),
          control_steps: int = typer.Option(100, min=1, help="control steps per episode"),
          arch: Arch = _arch_option(),
          threads: int = typer.Option(0, min=0, help="Taichi CPU threads (0: all)")):
    """Measure simulator throughput on full open-loop episodes.

    Prints robot-env-steps/s (wall and per CPU second) of random 3x3 bodies for every batch
    size and precision, and the per-core ratio to EvoGym.
    """
    from benchmarks import bench_sim          # the repository root (this file's folder) is on sys.path
    try:
        sizes_, precisions_ = _int_list(sizes, "--sizes"), tuple(precisions.split(","))
        bench_sim.check(sizes_, precisions_, control_steps, arch.value)
    except ValueError as err:
        _fail(str(err))
    if threads:
        os.environ[THREADS_ENV] = str(threads)
    rows = bench_sim.run(sizes_, precisions_, control_steps, arch=arch.value,
                         log=lambda line: (_note if "warming up" in line else typer.echo)(line))
    bench_sim.print_evogym_ratio(rows, log=typer.echo)


def _read_ids(path: Optional[Path], grid: str):
    """Morphology ids from a text or .npy file (None: no file)."""
    from evo.id_lists import read_ids
    return None if path is None else read_ids(path, grid)


@app.command()
def screen(grid: str = typer.Option("3x3"),
           ids: Optional[Path] = typer.Option(None, help="text or .npy file of morphology ids"),
           sample: Optional[int] = typer.Option(None, min=0, help="random sample of this many ids "
                                                "(0: all; default 1,000, or every id of --ids)"),
           seed: int = typer.Option(0, help="seeds the sample"),
           top: int = typer.Option(15, min=0, help="print this many best bodies"),
           batch_size: int = typer.Option(1024, min=1), precision: Precision = _precision_option(),
           arch: Arch = _arch_option(),
           out: Optional[Path] = typer.Option(None, help="write every body's result here (CSV)")):
    """Rank bodies by their best of 12 open-loop gaits.

    No training: each body's fitness is its best over 12 travelling-wave gaits.

    A cheap proxy of morphological potential (minutes for 1,000 bodies on a laptop), e.g. to
    pick promising bodies for `grad compare` when no landscape has been swept.
    """
    from evo.sweep import SweepConfig, select_ids
    from voxtaichi.gaits import rank_screen, screen_gaits
    from voxtaichi.morphology import bodies_from_ids
    try:
        if sample is None:
            sample = 0 if ids is not None else 1000
        config = SweepConfig(grid=grid, seed=seed, ids=_read_ids(ids, grid), sample=sample or None)
        chosen = select_ids(config)
        bodies = bodies_from_ids(chosen, config.grid)
        _note("screening (the first run compiles the simulator's kernels, about 20 s) ...")
        result = screen_gaits(bodies, batch_size=batch_size, precision=precision.value,
                              arch=arch.value, progress=True)
    except _user_errors() as err:
        _fail(str(err))
    table = rank_screen(chosen, bodies, result)
    typer.echo(table.head(top).to_string(index_names=False))
    typer.echo(f"{len(table):,} bodies: median best-gait fitness {table.fitness.median():.4f}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        table.to_csv(out)
        typer.echo(f"wrote {out}")


@app.command()
def sweep(grid: str = typer.Option("3x3", help="body grid: 2x2, 2x3, 3x2 or 3x3"),
          trainer: str = typer.Option("afpo-paper", help="controller trainer: afpo-paper (the "
                                      "paper's AFPO) or pgpe (evotorch's PGPE, same budget)"),
          generations: int = typer.Option(300, min=1, help="trainer generations per morphology, "
                                          "the initial population included (the paper's 300: "
                                          "the initial population and 299 after it)"),
          pop: int = typer.Option(20, min=1, help="trainer population per morphology"),
          ids: Optional[Path] = typer.Option(None, help="text or .npy file of morphology ids"),
          sample: int = typer.Option(0, min=0, help="random sample of this many ids (0: all)"),
          limit: Optional[int] = typer.Option(None, min=0, help="first N ids only"),
          shard: Optional[str] = typer.Option(None, metavar="I/N", help="train only block I (0..N-1) "
                                              "of N of the selection, into its own --out (e.g. one "
                                              "SLURM array task each); `landscape merge` joins them"),
          seed: int = typer.Option(0, help="seeds every morphology's trainer (with its id)"),
          out: Path = typer.Option(Path("runs/landscape"), help="landscape directory to write"),
          batch_size: int = typer.Option(64, min=1, help="morphologies trained together"),
          chunk_size: int = typer.Option(1000, min=1, help="most morphologies per stored file "
                                         "(each batch is stored as soon as it finishes)"),
          checkpoint_seconds: float = _checkpoint_seconds_option(),
          precision: Precision = _precision_option(), arch: Arch = _arch_option(),
          executor: Executor = typer.Option(Executor.local.value, help="where batches run"),
          address: Optional[str] = typer.Option(None, help="address of a running Ray cluster"),
          save_controllers: bool = typer.Option(False, help="store each best controller (for "
                                                "`render --landscape`)")):
    """Train a controller for every selected morphology (the paper's AFPO by default).

    Stores each morphology's best fitness and fitness trajectory.

    Resumable: rerun the same command after an interruption; a different configuration on the
    same directory is refused, and so is a non-empty directory that holds no sweep.
    """
    from evo import records
    from evo.sweep import SweepConfig, run_sweep, select_ids
    from voxtaichi.runtime import check_names
    try:                                     # every option is checked before any work
        config = SweepConfig(grid=grid, trainer=trainer, generations=generations, pop_size=pop,
                             seed=seed, precision=precision.value, arch=arch.value,
                             batch_size=batch_size,
                             chunk_size=chunk_size, save_controllers=save_controllers,
                             ids=_read_ids(ids, grid), sample=sample or None, limit=limit,
                             shard=_shard(shard))
        check_names(config.arch, config.precision)
        select_ids(config)
        records.check_output_dir(out)
    except _user_errors() as err:
        _fail(str(err))
    _note("sweep: checking what is stored, then timing one batch to estimate the cost (the "
          "first run compiles the simulator's kernels, about 20 s) ...")
    with _long_run():
        run_sweep(config, out, executor=executor.value, address=address,
                  checkpoint_seconds=checkpoint_seconds)


def _shard(text: Optional[str]) -> Optional[tuple[int, int]]:
    """"I/N" as (I, N)."""
    if text is None:
        return None
    index, _, count = text.partition("/")
    if not (index.strip().isdigit() and count.strip().isdigit()):
        raise ValueError(f"--shard must be I/N (block I of N, I = 0..N-1), e.g. 3/8; got {text!r}")
    return int(index), int(count)


@landscape_app.command("merge")
def landscape_merge(shards: list[Path] = typer.Argument(..., metavar="SHARD_DIR...",
                                                         help="the N directories of `sweep --shard I/N`"),
                    out: Path = typer.Option(..., help="new landscape directory")):
    """Join the shards of one sweep into the landscape of the whole (checked: same settings,
    every shard once and finished)."""
    from evo.shards import merge_shards
    try:
        merge_shards(shards, out, log=_note)
    except _user_errors() as err:
        _fail(str(err))


@landscape_app.command("import")
def landscape_import(raw: Path = typer.Option(..., help="raw_results.npy"),
                     updated: Optional[Path] = typer.Option(None, help="updated_results.pkl"),
                     out: Path = typer.Option(..., help="new landscape directory"),
                     grid: str = typer.Option("3x3")):
    """Import the paper's published landscape files."""
    from evo.landscape_io import import_landscape
    try:
        n = import_landscape(raw, out, updated_path=updated, grid=grid)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(f"imported {n:,} morphologies into {out}")


@landscape_app.command("verify")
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
    from evo.verify import reevaluate_landscape
    try:
        table = reevaluate_landscape(directory, sample=sample or None, seed=seed, top=top,
                                     precision=precision, arch=arch)
    except _user_errors() as err:
        _fail(str(err))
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


@landscape_app.command("best")
def landscape_best(directory: Path = typer.Option(..., "--dir", help="landscape directory"),
                   n: int = typer.Option(5, help="how many bodies"),
                   ids_only: bool = typer.Option(False, help="print only the ids, one per line")):
    """The fittest bodies of a landscape: by T (updated_fitness) where the landscape has it."""
    from evo.records import UPDATED, best_morphologies, column_names
    if n < 1:
        _fail(f"--n must be at least 1; got {n}")
    try:
        by = UPDATED if UPDATED in column_names(directory) else "best_fitness"
        best = best_morphologies(directory, n, by=by)
    except _user_errors() as err:
        _fail(str(err))
    if ids_only:
        typer.echo("\n".join(str(i) for i in best["morphology_id"]))
    else:
        typer.echo(best.to_string(index=False, float_format=lambda v: f"{v:.6f}"))


@landscape_app.command("export")
def landscape_export(directory: Path = typer.Option(..., "--dir", help="landscape directory"),
                     raw: Path = typer.Option(..., help="raw_results.npy to write"),
                     updated: Optional[Path] = typer.Option(None, help="updated_results.pkl")):
    """Export a landscape directory in the paper's file formats."""
    from evo.landscape_io import export_landscape
    try:
        n = export_landscape(directory, raw, updated_path=updated)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(f"exported {n:,} morphologies to {raw}")


@app.command()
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
           steps: int = typer.Option(MAX_ENV_STEPS, min=1, help="env steps"),
           stride: int = typer.Option(2, min=1, help="draw every STRIDE-th env step"),
           fps: float = typer.Option(25.0, min=0.1, help="frames per second"),
           width: int = typer.Option(480, min=16, help="frame width in pixels"),
           height: int = typer.Option(240, min=16, help="frame height in pixels"),
           voxel_px: int = typer.Option(24, min=1, help="pixels per voxel"),
           follow: bool = typer.Option(True, help="camera follows the robot"),
           period: int = typer.Option(4, min=1, help="control steps per cycle of the open-loop gait"),
           precision: Precision = _precision_option(), arch: Arch = _arch_option()):
    """Render one Walker-v0 episode to a GIF or MP4.

    The controller: a landscape's (--landscape --morphology), a co-optimization run's champion
    (--coopt --run), a weights file (--weights, for --body or --morphology), or the open-loop
    gait. MP4 needs imageio-ffmpeg.
    """
    from evo.coopt_records import read_champion
    from evo.records import read_controller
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
        if landscape is not None:
            grid_text, controller = read_controller(landscape, morphology)
            own = body_from_id(morphology, parse_grid(grid_text))
        elif coopt is not None:
            grid_text, champion, controller, fitness = read_champion(coopt, run)
            own = body_from_id(champion, parse_grid(grid_text))
            _note(f"run {run}'s champion: morphology {champion} ({format_body(own)}), recorded "
                  f"fitness {fitness:.4f}")
        elif morphology is not None:
            own = body_from_id(morphology, parse_grid(grid))
        if own is not None and body is not None and format_body(parse_body(body)) != format_body(own):
            raise ValueError(f"--body {body} is not that morphology ({format_body(own)})")
        grid_body = own if own is not None else parse_body(body or "3,3,3/3,0,3/3,0,3")
        if weights is not None:
            controller = load_weights(weights, grid_body.shape)
        config = FrameConfig(width=width, height=height, voxel_px=voxel_px, follow=follow)
        result = render_walk(grid_body, out, controller, max_env_steps=steps, stride=stride,
                             fps=fps, config=config, period=period, precision=precision.value,
                             arch=arch.value)
    except _user_errors() + (MissingEncoderError,) as err:
        _fail(str(err))
    ended = ("time limit" if result["done_at"] < 0
             else f"terminated at env step {result['done_at']}")
    typer.echo(f"wrote {result['path']}: {result['n_frames']} frames, fitness "
               f"{result['fitness']:.4f} ({result['env_steps']} env steps, {ended}); simulated "
               f"in {result['sim_seconds']:.1f} s, rendered in {result['render_seconds']:.1f} s")


@app.command()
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
            shape = parse_grid(grid)
            for token in ids.split(","):
                if not token.strip().isdigit():
                    raise ValueError(f"invalid morphology id {token.strip()!r} in --ids")
                grids.append(body_from_id(int(token), shape))
                names.append(token.strip())
        if landscape is not None:
            from evo.records import best_morphologies
            best = best_morphologies(landscape, top)
            for mid, g, fit in zip(best["morphology_id"], best["grid"], best["best_fitness"]):
                grids.append(body_from_id(int(mid), parse_grid(g)))
                names.append(f"{mid}\n{fit:.3f}")
        if coopt is not None:
            from evo.coopt_records import lineage_bodies
            shape, trail = lineage_bodies(coopt, run)
            for mid, generation in trail:
                grids.append(body_from_id(mid, shape))
                names.append(f"{mid}\ngen {generation}")
        if not grids:
            raise ValueError("nothing to draw: give --body, --ids, --landscape or --coopt")
        image = draw_bodies(grids, n_cols=cols, cell_px=cell_px,
                            labels=names if labels else None)
        save_image(image, out)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(f"wrote {out}: {len(grids)} bodies, {image.shape[1]}x{image.shape[0]} px")


grad_app = typer.Typer(**TYPER, help="Gradient training through the differentiable simulator.")
app.add_typer(grad_app, name="grad")


def _numbers(values, fmt: str = ".4f") -> str:
    return " ".join(format(float(v), fmt) for v in values)


def _grad_config(iterations, lr, horizon, clip, open_loop, truncate, precision):
    from evo.gradient import GradConfig
    return GradConfig(iterations=iterations, lr=lr, horizon=horizon, clip_norm=clip,
                      open_loop=open_loop, truncate=truncate, precision=precision)


@grad_app.command("train")
def grad_train(morphology: list[int] = typer.Option(..., metavar="ID", help="morphology id (repeat for several bodies)"),
               grid: str = typer.Option("3x3"), iterations: int = typer.Option(50, min=1, help="Adam steps"),
               lr: float = typer.Option(0.01, help="Adam learning rate"),
               horizon: int = typer.Option(MAX_ENV_STEPS, min=1, help="env steps per training episode"),
               clip: float = typer.Option(1.0, min=0.0, help="gradient norm limit per body (0: none)"),
               open_loop: bool = typer.Option(False, help="train action sequences, not the MLP"),
               truncate: int = typer.Option(0, min=0, help="backprop window in control steps (0: all)"),
               seed: int = typer.Option(0), precision: Precision = _precision_option(),
               init_gait: bool = typer.Option(False, help="open loop: start from each body's best travelling wave"),
               out: Optional[Path] = typer.Option(None, help="write the training log (JSON) here")):
    """Train controllers by gradient ascent through the physics.

    Adam on each body's episode fitness, backpropagated through the physics; prints the
    fitness of every iteration.
    """
    import json

    import numpy as np

    from evo.gradient import EXPLODING_NORM, exploding, gait_start, train_gradient
    from voxtaichi.morphology import bodies_from_ids

    warned = set()

    def log(m):
        typer.echo(f"iteration {m['iteration']:4d}  fitness {_numbers(m['fitness'], '8.4f')}"
                   f"  |grad| {_numbers(m['grad_norm'], '.2e')}  ({m['seconds']:.0f} s)")
        for i in sorted(set(np.flatnonzero(exploding(m["grad_norm"]))) - warned):
            warned.add(i)
            _note(f"warning: morphology {morphology[i]}: gradient norm {m['grad_norm'][i]:.1e} "
                  f"(> {EXPLODING_NORM:.0e}) at iteration {m['iteration']}: the episode's contact "
                  "dynamics are chaotic, so the clipped step says little (docs/gradients.md, "
                  "'Why: exploding gradients'); a shorter --horizon or --truncate 20 helps")
    try:
        if init_gait and not open_loop:
            raise ValueError("--init-gait starts open-loop training: add --open-loop")
        bodies = bodies_from_ids(np.array(morphology), grid)
        config = _grad_config(iterations, lr, horizon, clip, open_loop, truncate, precision.value)
        start = None
        if init_gait:
            start, gait_fitness = gait_start(bodies, horizon, precision.value)
            typer.echo(f"starting from the best travelling waves (full-episode fitness "
                       f"{_numbers(gait_fitness)})")
        _note("compiling the differentiable simulator's kernels and running the first iteration "
              "(about 70 s on 2 cores the first time, seconds once cached) ...")
        result = train_gradient(bodies, morphology, seed=seed, config=config, init_params=start, callback=log)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(f"best fitness {_numbers(result.best_fitness)}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result.to_dict()))


@grad_app.command("compare")
def grad_compare(morphology: list[int] = typer.Option(..., metavar="ID", help="morphology id (repeat for several bodies)"),
                 grid: str = typer.Option("3x3"),
                 generations: int = typer.Option(5, min=1, help="AFPO generations, the initial "
                                                 "population included (sets the budget)"),
                 pop: int = typer.Option(8, min=2, help="AFPO population per body"),
                 lr: float = typer.Option(0.01, min=0.0, help="Adam learning rate"),
                 horizon: int = typer.Option(MAX_ENV_STEPS, min=1, help="env steps per training episode"),
                 clip: float = typer.Option(1.0, min=0.0, help="gradient norm limit per body (0: none)"),
                 open_loop: bool = typer.Option(False, help="train action sequences, not the MLP"),
                 truncate: int = typer.Option(0, min=0, help="backprop window in control steps (0: all)"),
                 seed: int = typer.Option(0, help="seeds both trainers"),
                 precision: Precision = _precision_option(),
                 max_iterations: Optional[int] = typer.Option(
                     None, help="cap on gradient iterations (default: 4 x AFPO's episodes per body)"),
                 log_every: int = typer.Option(10, min=1, help="print progress every this many generations/iterations"),
                 out: Path = typer.Option(Path("runs/grad-compare"))):
    """Compare gradient training with AFPO at equal env steps.

    Both train each body with the same simulated env steps; writes compare.json and
    compare.png (best fitness against simulated env steps).
    """
    import numpy as np

    from evo.afpo import AFPOConfig
    from analysis.grad_summary import plot_compare
    from evo.gradient import compare, save_compare
    from voxtaichi.morphology import bodies_from_ids

    def log(kind, m):
        step = m["generation"] if kind == "afpo" else m["iteration"]
        if step % max(log_every, 1) == 0:
            best = m["best_fitness"] if kind == "afpo" else m["fitness"]
            label = "AFPO generation" if kind == "afpo" else "gradient iteration"
            typer.echo(f"{label} {step:4d}  {'best' if kind == 'afpo' else 'fitness'} "
                       f"{_numbers(best, '8.4f')}")
    try:
        _note("AFPO first, then gradient training (the first run compiles both simulators' "
              "kernels, about 40 s) ...")
        report = compare(bodies_from_ids(np.array(morphology), grid), morphology, seed=seed,
                         afpo=AFPOConfig(pop_size=pop, generations=generations),
                         grad=_grad_config(0, lr, horizon, clip, open_loop, truncate, precision.value),
                         max_iterations=max_iterations, callback=log)
    except _user_errors() as err:
        _fail(str(err))
    for row in report["bodies"]:
        typer.echo(f"id {row['morphology_id']}: AFPO {row['afpo_best']:.4f}, gradient {row['grad_best']:.4f} "
                   f"(re-evaluated {row['grad_best_reevaluated']:.4f}; {row['afpo']['env_steps'][-1]:,} / "
                   f"{row['grad']['env_steps'][-1]:,} env steps)")
    path = save_compare(report, out)
    plot_compare(report, out / "compare.png")
    typer.echo(f"wrote {path} and {out / 'compare.png'}")


@grad_app.command("summary")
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
    except (*_user_errors(), KeyError) as err:
        _fail(str(err))
    wide = table.pivot_table(index=["morphology_id", "body"], columns="method", values="fitness", sort=False)
    steps = table.groupby("method", sort=False).env_steps.max()
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        typer.echo(wide.round(4).to_string())
    typer.echo("env steps per body: " + "; ".join(f"{m}: {s:,}" for m, s in steps.items()))
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_budget_curves(reports, out, long_afpo, long_label, screen_table)
    table.to_csv(out.with_suffix(".csv"), index=False)
    typer.echo(f"wrote {out} and {out.with_suffix('.csv')}")


# ------------------------------------------------------------------------------ analyses
analyze_app = typer.Typer(no_args_is_help=True, help="The paper's analyses of a landscape and "
                          "co-optimization records: PNG figures and JSON numbers.")
app.add_typer(analyze_app, name="analyze")

def _analyze_command(name: str, help_text: str):
    def command(landscape: Optional[Path] = typer.Option(None, help="landscape directory (sweep, import or update)"),
                runs: Optional[list[Path]] = typer.Option(None, metavar="DIR", help="a `cli.py coopt` output directory (repeat)"),
                out: Path = typer.Option(Path("runs/analysis"), help="output directory")):
        from analysis.inputs import RecordsError
        from analysis.report import analyze
        if name == "all":
            _note("analyze all: every analysis whose inputs are given (minutes on 2 cores for a study; "
                  "robustness re-simulates the champions) ...")
        try:
            result = analyze(name, landscape, runs or [], out)
        except (*_user_errors(), RecordsError) as err:
            _fail(str(err))
        if name == "all":
            results, skipped, report = result
            for r in results:
                typer.echo(f"{r.name}: {', '.join(p.name for p in r.figures)}")
            for n, reason in skipped.items():
                typer.echo(f"{n}: not run ({reason})")
            typer.echo(f"wrote {report}")
        else:
            typer.echo(result.summary)
            typer.echo(f"wrote {out / (name + '.json')} and {', '.join(str(p) for p in result.figures)}")
    command.__doc__ = help_text
    analyze_app.command(name)(command)


def _analyze_commands() -> None:
    from analysis.registry import ALL_HELP, ANALYSES
    for spec in ANALYSES.values():
        _analyze_command(spec.name, spec.help)
    _analyze_command("all", ALL_HELP)


_analyze_commands()


@analyze_app.command("findings")
def analyze_findings(study: list[str] = typer.Option(..., metavar="LABEL=DIR", help="LABEL=DIR: an `analyze all` output "
                                                      "directory (repeat, one per column)")):
    """The paper's findings beside each study's, as a markdown table (docs/reproduction.md)."""
    from analysis.findings import findings_table
    studies = {}
    for item in study:
        label, sep, directory = item.partition("=")
        if not sep or not label or not directory:
            _fail(f"--study must be LABEL=DIR, e.g. 2x2=studies/2x2/analysis; got {item!r}")
        studies[label] = Path(directory)
    try:
        typer.echo(findings_table(studies))
    except _user_errors() as err:
        _fail(str(err))


@analyze_app.command("compare")
def analyze_compare(a: Path = typer.Option(..., help="the first landscape directory (the baseline)"),
                    b: Path = typer.Option(..., help="the second landscape of the same bodies"),
                    labels: str = typer.Option("", help="LABEL_A,LABEL_B for the figure (default: "
                                               "the directory names)"),
                    name: str = typer.Option("compare", help="stem of the JSON and PNG files"),
                    out: Path = typer.Option(Path("runs/analysis"), help="output directory"),
                    common: bool = typer.Option(False, help="compare the bodies both hold (e.g. "
                                                "a replicate sweep of some of the bodies)")):
    """Two landscapes of the same bodies (e.g. two trainers): gain per body, rank agreement."""
    from analysis.landscape_compare import compare_landscapes
    pair = tuple(labels.split(",")) if labels else None
    if pair is not None and len(pair) != 2:
        _fail(f"--labels must be two comma-separated names; got {labels!r}")
    try:
        result = compare_landscapes(a, b, out, labels=pair, name=name, common=common)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(result.summary)
    typer.echo(f"wrote {out / (name + '.json')} and {result.figures[0]}")


@landscape_app.command("update")
def landscape_update(landscape: Path = typer.Option(..., help="the swept landscape directory"),
                     runs: list[Path] = typer.Option(..., help="a `cli.py coopt` output directory (repeat)"),
                     out: Path = typer.Option(..., help="new landscape directory")):
    """Write a landscape whose fitness is raised to the best any co-optimization run observed."""
    from analysis.inputs import RecordsError
    from analysis.report import write_update
    try:
        manifest = write_update(landscape, runs, out)
    except (*_user_errors(), RecordsError) as err:
        _fail(str(err))
    by = ", ".join(f"{n:,} by {a}" for a, n in manifest["n_updated_by_algorithm"].items())
    typer.echo(f"updated {manifest['n_updated']:,} of {manifest['n_morphologies']:,} bodies ({by or 'none'}); "
               f"wrote {out}")


coopt_app = typer.Typer(no_args_is_help=True, help="Brain-body co-optimization (AFPO, MIP, "
                        "MAP-Elites) and the morphology-only and control-only treatments; every "
                        "selection is recorded (docs/coopt.md).")
app.add_typer(coopt_app, name="coopt")

def _spec(algorithm: str):
    from evo.coopt import ALGORITHMS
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
_GRID = typer.Option("3x3", help="body grid: 2x2, 2x3, 3x2 or 3x3")
_SEED = typer.Option(0, help="run r draws from the seed sequence (seed, r)")
_OUT = typer.Option(None, help="records directory (default runs/coopt-ALGORITHM)")
_EXECUTOR = typer.Option("local", help="local, or ray (splits each generation's batch over workers)")
_ADDRESS = typer.Option(None, help="address of a running Ray cluster")
_CHECKPOINT = typer.Option(100, min=1, help="generations between stored chunks and checkpoints")
_CHECKPOINT_SECONDS = _checkpoint_seconds_option()
_INJECTION = typer.Option(1, min=0, help="random individuals added each generation")
_EXTEND = typer.Option(False, help="run the runs stored in --out on to a larger --generations "
                                   "(records as if run that long from the start)")


def _coopt(algorithm: str, options: dict) -> None:
    """Builds the configuration from a coopt command's options and runs it."""
    from evo.coopt import CooptConfig
    from evo.coopt_driver import run_coopt
    options = dict(options)
    out = options.pop("out") or Path(f"runs/coopt-{algorithm}")
    executor, address = options.pop("executor"), options.pop("address")
    run_ids = options.pop("run_ids")
    checkpoint_seconds, extend = options.pop("checkpoint_seconds"), options.pop("extend")
    for name in ("precision", "arch"):                   # enum choices to their names
        if name in options:
            options[name] = getattr(options[name], "value", options[name])
    try:
        if run_ids is not None:
            tokens = [t.strip() for t in run_ids.split(",")]
            if not all(t.isdigit() for t in tokens):
                raise ValueError(f"--run-ids must be comma-separated run indices, got {run_ids!r}")
            run_ids = tuple(int(t) for t in tokens)
        config = CooptConfig(algorithm=algorithm, n_runs=options.pop("runs"), run_ids=run_ids,
                             pop_size=options.pop("pop"), **options)
    except _user_errors() as err:
        _fail(str(err))
    with _long_run():
        run_coopt(config, out, executor=executor, address=address,
                  checkpoint_seconds=checkpoint_seconds, extend=extend)


def _co_optimizer_command(algorithm: str, summary: str) -> None:
    """Registers `coopt ALGORITHM` for one of the three co-optimizers (the same options)."""
    def command(runs: Optional[int] = _runs_option(algorithm), run_ids: Optional[str] = _RUN_IDS,
                generations: Optional[int] = _generations_option(algorithm),
                pop: Optional[int] = _pop_option(algorithm),
                grid: str = _GRID, seed: int = _SEED, out: Optional[Path] = _OUT,
                precision: Precision = _precision_option(), arch: Arch = _arch_option(),
                executor: str = _EXECUTOR,
                address: Optional[str] = _ADDRESS, checkpoint_every: int = _CHECKPOINT,
                checkpoint_seconds: float = _CHECKPOINT_SECONDS,
                random_injection: int = _INJECTION, extend: bool = _EXTEND):
        options = dict(locals())
        del options["algorithm"]  # the closure's variable, not an option
        _coopt(algorithm, options)
    command.__doc__ = summary
    coopt_app.command(algorithm)(command)


for _algorithm, _summary in [
        ("afpo", "Age-fitness Pareto optimisation of bodies and brains (the authors' "
                 "co-optimization rule)."),
        ("mip", "Morphological innovation protection: AFPO in which a body mutant starts at age 0."),
        ("map-elites", "MAP-Elites over (actuator voxels, passive voxels): 28 cells on 3x3.")]:
    _co_optimizer_command(_algorithm, _summary)


@coopt_app.command("morph-only")
def coopt_morph_only(landscape: Path = typer.Option(..., help="landscape directory (cli.py sweep)"),
                     updated: bool = typer.Option(False, help="use its updated fitness values"),
                     runs: Optional[int] = _runs_option("morph-only"), run_ids: Optional[str] = _RUN_IDS,
                     generations: Optional[int] = _generations_option("morph-only"),
                     pop: Optional[int] = _pop_option("morph-only"),
                     grid: str = _GRID, seed: int = _SEED, out: Optional[Path] = _OUT,
                     checkpoint_every: int = _CHECKPOINT,
                     checkpoint_seconds: float = _CHECKPOINT_SECONDS,
                     random_injection: int = _INJECTION, extend: bool = _EXTEND):
    """AFPO over bodies alone, fitness read from a landscape (no simulation: seconds)."""
    _coopt("morph-only", {**locals(), "executor": "local", "address": None})


@coopt_app.command("control-only")
def coopt_control_only(morphology: Optional[int] = typer.Option(None, min=0, help="id of the fixed body"),
                       landscape: Optional[Path] = typer.Option(None, help="instead of --morphology: "
                                                                "the body ranked --rank in this landscape"),
                       rank: int = typer.Option(1, min=1, help="rank in --landscape (1: its best body; "
                                                "an updated landscape ranks by T)"),
                       runs: Optional[int] = _runs_option("control-only"), run_ids: Optional[str] = _RUN_IDS,
                       generations: Optional[int] = _generations_option("control-only"),
                       pop: Optional[int] = _pop_option("control-only"),
                       grid: str = _GRID, seed: int = _SEED, out: Optional[Path] = _OUT,
                       precision: Precision = _precision_option(), arch: Arch = _arch_option(),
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
    if (morphology is None) == (landscape is None):
        _fail("give --morphology ID or --landscape DIR (with --rank), not both or neither")
    if landscape is not None:
        from evo.records import best_morphologies, read_manifest
        try:
            by = "updated_fitness" if (read_manifest(landscape) or {}).get("updated") else "best_fitness"
            best = best_morphologies(landscape, rank, by=by)
        except _user_errors() as err:
            _fail(str(err))
        if len(best) < rank:
            _fail(f"{landscape} holds {len(best)} bodies; there is no rank {rank}")
        options["morphology"] = int(best["morphology_id"].iloc[rank - 1])
        _note(f"control-only on morphology {options['morphology']}, rank {rank} of {landscape} by {by}")
    _coopt("control-only", options)


if __name__ == "__main__":
    app()
