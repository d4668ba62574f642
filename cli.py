"""voxtaichi command line: a thin layer over the voxtaichi, evo and analysis packages.

Run `python cli.py --help`; every command has its own `--help`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="EvoGym-faithful soft-robot simulation and brain-body co-optimization.")
space_app = typer.Typer(no_args_is_help=True, help="The morphology space of a grid.")
landscape_app = typer.Typer(no_args_is_help=True, help="Landscape files: import and export.")
app.add_typer(space_app, name="space")
app.add_typer(landscape_app, name="landscape")


def _fail(message: str):
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def _user_errors():
    """Exceptions that are the user's input, reported as one line instead of a traceback."""
    from evo.records import LandscapeFileError
    from evo.sweep import SweepConfigError
    from voxtaichi.morphology import InvalidBodyError
    return (InvalidBodyError, SweepConfigError, LandscapeFileError, ValueError, FileNotFoundError)


@space_app.command("count")
def space_count(grid: str = typer.Option("3x3", help="grid as ROWSxCOLS")):
    """Count the viable morphologies of a grid (4-connected, at least 3 actuators)."""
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
             steps: int = typer.Option(500, help="env steps"),
             period: int = typer.Option(4, help="control steps per gait cycle"),
             precision: str = typer.Option("f64"), arch: str = typer.Option("cpu")):
    """Run one Walker-v0 episode with a default open-loop gait; print fitness and distance.

    The gait: actuators oscillate between 0.6 and 1.6 with a phase that advances by a quarter
    cycle per column, a travelling wave that makes most walkers move forward.
    """
    import numpy as np

    import voxtaichi
    from voxtaichi.gaits import travelling_wave
    from voxtaichi.morphology import parse_body
    from voxtaichi.tasks.walker import center_of_mass
    try:
        grid = parse_body(body)
        actions = travelling_wave(grid.shape, -(-steps // 5), period)
        out = voxtaichi.rollout_open_loop(grid[None], actions[None], max_env_steps=steps,
                                          precision=precision, arch=arch)
    except _user_errors() as err:
        _fail(str(err))
    pos = out["positions"][0]
    n_pts = int(np.sum(~np.isnan(pos[0, :, 0])))
    last = int(out["env_steps"][0])
    com = center_of_mass(np.stack([pos[0, :n_pts], pos[last, :n_pts]]), np.array([n_pts] * 2))
    ended = {-1: "time limit"}.get(int(out["done_at"][0]), f"terminated at env step {last}")
    typer.echo(f"body {body}: fitness {out['fitness'][0]:.4f}, distance "
               f"{com[1, 0] - com[0, 0]:.4f} ({last} env steps, {ended})")


@app.command()
def bench(sizes: str = typer.Option("1,64,1024,8192", help="batch sizes"),
          precisions: str = typer.Option("f64,f32"),
          control_steps: int = typer.Option(100, help="control steps per episode"),
          arch: str = typer.Option("cpu"),
          threads: int = typer.Option(0, help="Taichi CPU threads (0: all)")):
    """Simulator throughput: robot-env-steps/s (wall and per CPU second) of full open-loop
    episodes (random 3x3 bodies), and the per-core ratio to EvoGym."""
    if threads:
        os.environ["VOXTAICHI_THREADS"] = str(threads)
    sys.path.insert(0, str(Path(__file__).parent))
    from benchmarks import bench_sim
    rows = bench_sim.run(tuple(int(s) for s in sizes.split(",")), tuple(precisions.split(",")),
                         control_steps, arch=arch)
    bench_sim.print_evogym_ratio(rows)


def _read_ids(path: Optional[Path]):
    """Morphology ids from a text or .npy file (None: no file)."""
    import numpy as np
    if path is None:
        return None
    return tuple(int(i) for i in (np.load(path) if path.suffix == ".npy"
                                  else np.loadtxt(path, dtype=np.int64, ndmin=1)))


@app.command()
def screen(grid: str = typer.Option("3x3"),
           ids: Optional[Path] = typer.Option(None, help="text or .npy file of morphology ids"),
           sample: Optional[int] = typer.Option(1000, help="random sample of this many ids (0: all)"),
           seed: int = typer.Option(0, help="seeds the sample"),
           top: int = typer.Option(15, help="print this many best bodies"),
           batch_size: int = typer.Option(1024), precision: str = typer.Option("f64"),
           arch: str = typer.Option("cpu"),
           out: Optional[Path] = typer.Option(None, help="write every body's result here (CSV)")):
    """Rank bodies without training: best fitness over 12 open-loop travelling-wave gaits.

    A cheap proxy of morphological potential (minutes for 1,000 bodies on a laptop), e.g. to
    pick promising bodies for `grad compare` when no landscape has been swept.
    """
    import pandas as pd

    from evo.sweep import SweepConfig, select_ids
    from voxtaichi.gaits import gait_family, screen_gaits
    from voxtaichi.morphology import bodies_from_ids, format_body
    try:
        config = SweepConfig(grid=grid, seed=seed, ids=_read_ids(ids), sample=sample or None)
        chosen = select_ids(config)
        bodies = bodies_from_ids(chosen, config.grid)
        result = screen_gaits(bodies, batch_size=batch_size, precision=precision, arch=arch, progress=True)
    except _user_errors() as err:
        _fail(str(err))
    family = gait_family()
    table = pd.DataFrame(dict(
        morphology_id=chosen, body=[format_body(b) for b in bodies], fitness=result["fitness"],
        gait=[" ".join(f"{k}={v}" for k, v in family[g].items()) for g in result["gait"]]))
    table = table.sort_values(["fitness", "morphology_id"], ascending=[False, True], ignore_index=True)
    table.index += 1
    typer.echo(table.head(top).to_string(index_names=False))
    typer.echo(f"{len(table):,} bodies: median best-gait fitness {table.fitness.median():.4f}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        table.rename_axis("rank").to_csv(out)
        typer.echo(f"wrote {out}")


@app.command()
def sweep(grid: str = typer.Option("3x3"),
          trainer: str = typer.Option("afpo-paper", help="controller trainer: afpo-paper (the paper's) or pgpe (evotorch's PGPE, same budget)"),
          generations: int = typer.Option(300, help="AFPO generations per morphology, the initial population included"),
          pop: int = typer.Option(20, help="AFPO population per morphology"),
          ids: Optional[Path] = typer.Option(None, help="text or .npy file of morphology ids"),
          sample: Optional[int] = typer.Option(None, help="random sample of this many ids"),
          limit: Optional[int] = typer.Option(None, help="first N ids only"),
          seed: int = typer.Option(0), out: Path = typer.Option(Path("runs/landscape")),
          batch_size: int = typer.Option(64, help="morphologies trained together"),
          chunk_size: int = typer.Option(1000, help="morphologies per stored file"),
          precision: str = typer.Option("f64"), arch: str = typer.Option("cpu"),
          executor: str = typer.Option("local", help="local or ray"),
          address: Optional[str] = typer.Option(None, help="address of a running Ray cluster"),
          save_controllers: bool = typer.Option(False, help="store each best controller")):
    """Train a controller for every selected morphology and store its fitness trajectory.

    Resumable: rerun the same command after an interruption; a different configuration on
    the same directory is refused.
    """
    import numpy as np

    from evo.sweep import SweepConfig, run_sweep
    try:
        config = SweepConfig(grid=grid, trainer=trainer, generations=generations, pop_size=pop, seed=seed,
                             precision=precision, arch=arch, batch_size=batch_size,
                             chunk_size=chunk_size, save_controllers=save_controllers,
                             ids=_read_ids(ids), sample=sample, limit=limit)
        run_sweep(config, out, executor=executor, address=address)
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


def _landscape_controller(directory: Path, morphology_id: int):
    """(grid text, best weights [W]) of one morphology of a sweep directory; reads the
    weights of the one chunk file that holds it."""
    import numpy as np
    import pyarrow.parquet as pq

    from evo.records import (WEIGHTS, LandscapeFileError, check_chunk, chunk_files,
                             load_landscape, read_column)
    frame = load_landscape(directory, columns=["morphology_id", "grid"])
    hit = np.flatnonzero(frame["morphology_id"].to_numpy() == morphology_id)
    if not hit.size:
        raise LandscapeFileError(f"{directory}: no morphology {morphology_id} in this landscape")
    grid = str(frame["grid"].iloc[int(hit[0])])
    for _, _, path in chunk_files(directory):
        rows = np.flatnonzero(read_column(path, "morphology_id") == morphology_id)
        if rows.size:
            if WEIGHTS not in check_chunk(path).names:
                raise LandscapeFileError(f"{directory}: no controller weights stored (run the "
                                         "sweep with --save-controllers)")
            value = pq.read_table(path, columns=[WEIGHTS]).column(WEIGHTS)[int(rows[0])].as_py()
            if value is None:
                raise LandscapeFileError(f"{path}: no weights stored for morphology "
                                         f"{morphology_id}")
            return grid, np.asarray(value, dtype=np.float64)
    raise LandscapeFileError(f"{directory}: no chunk file holds morphology {morphology_id}")


@app.command()
def render(body: Optional[str] = typer.Option(None, help="rows separated by '/', material "
                                              "codes by ',' (default 3,3,3/3,0,3/3,0,3, or "
                                              "the body of --morphology)"),
           weights: Optional[Path] = typer.Option(None, help=".npy file of MLP weights (1417 "
                                                  "for 3x3); default: the open-loop gait"),
           landscape: Optional[Path] = typer.Option(None, help="sweep directory holding the "
                                                    "controller of --morphology"),
           morphology: Optional[int] = typer.Option(None, help="morphology id in --landscape"),
           out: Path = typer.Option(Path("walk.gif"), help="output .gif or .mp4"),
           steps: int = typer.Option(500, help="env steps"),
           stride: int = typer.Option(2, help="draw every STRIDE-th env step"),
           fps: float = typer.Option(25.0, help="frames per second"),
           width: int = typer.Option(480), height: int = typer.Option(240),
           voxel_px: int = typer.Option(24, help="pixels per voxel"),
           follow: bool = typer.Option(True, help="camera follows the robot"),
           period: int = typer.Option(4, help="control steps per cycle of the open-loop gait"),
           precision: str = typer.Option("f64"), arch: str = typer.Option("cpu")):
    """Render one Walker-v0 episode to an animated GIF (or MP4 with imageio-ffmpeg)."""
    from voxtaichi.morphology import body_from_id, format_body, parse_body, parse_grid
    from voxtaichi.render import FrameConfig, MissingEncoderError, load_weights, render_walk
    try:
        if (landscape is None) != (morphology is None):
            raise ValueError("--landscape and --morphology go together")
        if weights is not None and landscape is not None:
            raise ValueError("give --weights or --landscape/--morphology, not both")
        controller = None
        if landscape is not None:
            grid, controller = _landscape_controller(landscape, morphology)
            own = body_from_id(morphology, parse_grid(grid))
            if body is not None and format_body(parse_body(body)) != format_body(own):
                raise ValueError(f"--body {body} is not morphology {morphology} "
                                 f"({format_body(own)})")
            body = format_body(own)
        grid_body = parse_body(body or "3,3,3/3,0,3/3,0,3")
        if weights is not None:
            controller = load_weights(weights, grid_body.shape)
        config = FrameConfig(width=width, height=height, voxel_px=voxel_px, follow=follow)
        result = render_walk(grid_body, out, controller, max_env_steps=steps, stride=stride,
                             fps=fps, config=config, period=period, precision=precision,
                             arch=arch)
    except _user_errors() + (MissingEncoderError,) as err:
        _fail(str(err))
    ended = ("time limit" if result["done_at"] < 0
             else f"terminated at env step {result['done_at']}")
    typer.echo(f"wrote {result['path']}: {result['n_frames']} frames, fitness "
               f"{result['fitness']:.4f} ({result['env_steps']} env steps, {ended}); simulated "
               f"in {result['sim_seconds']:.1f} s, rendered in {result['render_seconds']:.1f} s")


@app.command()
def draw(body: Optional[list[str]] = typer.Option(None, help="a body (repeat for several)"),
         ids: Optional[str] = typer.Option(None, help="comma-separated morphology ids"),
         grid: str = typer.Option("3x3", help="grid of --ids"),
         landscape: Optional[Path] = typer.Option(None, help="draw the --top best bodies of "
                                                  "this landscape directory"),
         top: int = typer.Option(10, help="how many of the landscape's best bodies"),
         out: Path = typer.Option(Path("bodies.png"), help="output image (.png)"),
         cols: Optional[int] = typer.Option(None, help="bodies per row"),
         cell_px: int = typer.Option(20, help="pixels per voxel"),
         labels: bool = typer.Option(True, help="write ids (and fitness) under the bodies")):
    """Draw bodies as small coloured grids (rigid black, soft grey, actuators orange/blue)."""
    import numpy as np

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
            from evo.records import load_landscape
            frame = load_landscape(landscape, columns=["morphology_id", "grid", "best_fitness"])
            best = frame.sort_values("best_fitness", ascending=False, kind="stable").head(top)
            for mid, g, fit in zip(best["morphology_id"], best["grid"], best["best_fitness"]):
                grids.append(body_from_id(int(mid), parse_grid(g)))
                names.append(f"{mid}\n{fit:.3f}")
        if not grids:
            raise ValueError("nothing to draw: give --body, --ids or --landscape")
        image = draw_bodies(grids, n_cols=cols, cell_px=cell_px,
                            labels=names if labels else None)
        save_image(image, out)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(f"wrote {out}: {len(grids)} bodies, {image.shape[1]}x{image.shape[0]} px")


grad_app = typer.Typer(no_args_is_help=True,
                       help="Gradient-based controller training through the differentiable simulator.")
app.add_typer(grad_app, name="grad")


def _numbers(values, fmt: str = ".4f") -> str:
    return " ".join(format(float(v), fmt) for v in values)


def _grad_config(iterations, lr, horizon, clip, open_loop, truncate, precision):
    from evo.gradient import GradConfig
    return GradConfig(iterations=iterations, lr=lr, horizon=horizon, clip_norm=clip,
                      open_loop=open_loop, truncate=truncate, precision=precision)


@grad_app.command("train")
def grad_train(morphology: list[int] = typer.Option(..., help="morphology id (repeat for several bodies)"),
               grid: str = typer.Option("3x3"), iterations: int = typer.Option(50),
               lr: float = typer.Option(0.01, help="Adam learning rate"),
               horizon: int = typer.Option(500, help="env steps per training episode"),
               clip: float = typer.Option(1.0, help="gradient norm limit per body (0: none)"),
               open_loop: bool = typer.Option(False, help="train action sequences, not the MLP"),
               truncate: int = typer.Option(0, help="backprop window in control steps (0: all)"),
               seed: int = typer.Option(0), precision: str = typer.Option("f64"),
               init_gait: bool = typer.Option(False, help="open loop: start from each body's best travelling wave"),
               out: Optional[Path] = typer.Option(None, help="write the training log (JSON) here")):
    """Train each body's controller by Adam on its episode fitness, backpropagated through the
    physics; print the fitness of every iteration."""
    import json

    import numpy as np

    from evo.gradient import gait_start, train_gradient
    from voxtaichi.morphology import bodies_from_ids

    def log(m):
        typer.echo(f"iteration {m['iteration']:4d}  fitness {_numbers(m['fitness'], '8.4f')}"
                   f"  |grad| {_numbers(m['grad_norm'], '.2e')}  ({m['seconds']:.0f} s)")
    try:
        if init_gait and not open_loop:
            raise ValueError("--init-gait starts open-loop training: add --open-loop")
        bodies = bodies_from_ids(np.array(morphology), grid)
        config = _grad_config(iterations, lr, horizon, clip, open_loop, truncate, precision)
        start = None
        if init_gait:
            start, gait_fitness = gait_start(bodies, horizon, precision)
            typer.echo(f"starting from the best travelling waves (full-episode fitness "
                       f"{_numbers(gait_fitness)})")
        result = train_gradient(bodies, morphology, seed=seed, config=config, init_params=start, callback=log)
    except _user_errors() as err:
        _fail(str(err))
    typer.echo(f"best fitness {_numbers(result.best_fitness)}")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result.to_dict()))


@grad_app.command("compare")
def grad_compare(morphology: list[int] = typer.Option(..., help="morphology id (repeat for several bodies)"),
                 grid: str = typer.Option("3x3"),
                 generations: int = typer.Option(5, help="AFPO generations (sets the budget)"),
                 pop: int = typer.Option(8, help="AFPO population per body"),
                 lr: float = typer.Option(0.01), horizon: int = typer.Option(500),
                 clip: float = typer.Option(1.0), open_loop: bool = typer.Option(False),
                 truncate: int = typer.Option(0), seed: int = typer.Option(0),
                 precision: str = typer.Option("f64"),
                 max_iterations: Optional[int] = typer.Option(
                     None, help="cap on gradient iterations (default: 4 x AFPO's episodes per body)"),
                 log_every: int = typer.Option(10, help="print progress every this many generations/iterations"),
                 out: Path = typer.Option(Path("runs/grad-compare"))):
    """Gradient training against the paper's AFPO with the same simulated env steps; writes
    compare.json and compare.png (best fitness against simulated env steps)."""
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
        report = compare(bodies_from_ids(np.array(morphology), grid), morphology, seed=seed,
                         afpo=AFPOConfig(pop_size=pop, generations=generations),
                         grad=_grad_config(0, lr, horizon, clip, open_loop, truncate, precision),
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
def grad_summary(compare_dirs: list[Path] = typer.Option(..., "--compare", help="a grad compare output directory (repeat)"),
                 landscape: Optional[Path] = typer.Option(None, help="a sweep of the same bodies at a larger AFPO budget"),
                 screen_csv: Optional[Path] = typer.Option(None, "--screen", help="`python cli.py screen --out` CSV"),
                 out: Path = typer.Option(Path("runs/grad-summary.png"), help="figure; the table goes next to it (.csv)")):
    """Final fitness of every method per body (table) and best fitness against env steps (figure)."""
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


if __name__ == "__main__":
    app()
