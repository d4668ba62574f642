"""voxtaichi command line: a thin layer over the voxtaichi, evo and analysis packages.

Run `python cli.py --help`; every command has its own `--help`.
"""

from __future__ import annotations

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
    from voxtaichi.morphology import parse_body
    from voxtaichi.tasks.walker import center_of_mass
    try:
        grid = parse_body(body)
        n_ctrl = -(-steps // 5)
        k = np.arange(n_ctrl)[:, None]
        cols = np.tile(np.arange(grid.shape[1]), grid.shape[0])[None, :]
        actions = 1.1 + 0.5 * np.sin(2 * np.pi * (k / period - cols / 4))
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
          arch: str = typer.Option("cpu")):
    """Simulator throughput: robot-env-steps/s of full open-loop episodes (random 3x3 bodies)."""
    sys.path.insert(0, str(Path(__file__).parent))
    from benchmarks import bench_sim
    bench_sim.run(tuple(int(s) for s in sizes.split(",")), tuple(precisions.split(",")),
                  control_steps, arch=arch)


@app.command()
def sweep(grid: str = typer.Option("3x3"), generations: int = typer.Option(300),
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
        chosen = None
        if ids is not None:
            chosen = tuple(int(i) for i in (np.load(ids) if ids.suffix == ".npy"
                                            else np.loadtxt(ids, dtype=np.int64, ndmin=1)))
        config = SweepConfig(grid=grid, generations=generations, pop_size=pop, seed=seed,
                             precision=precision, arch=arch, batch_size=batch_size,
                             chunk_size=chunk_size, save_controllers=save_controllers,
                             ids=chosen, sample=sample, limit=limit)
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


if __name__ == "__main__":
    app()
