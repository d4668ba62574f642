"""`sweep`: train a controller for every selected morphology into a landscape directory."""

from __future__ import annotations

import enum
from pathlib import Path
from typing import Optional

import typer

from commands.common import (RAY_NOTE, Arch, Precision, address_option, arch_option,
                             checkpoint_seconds_option, fail, grid_option, ids_from_file,
                             long_run, note, precision_option, task_option, user_errors)
from voxtaichi import runtime

Executor = enum.Enum("Executor", {name: name for name in ("local", "ray")}, type=str)


def sweep(grid: str = grid_option(),
          task: str = task_option(),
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
          checkpoint_seconds: float = checkpoint_seconds_option(),
          precision: Precision = precision_option(), arch: Arch = arch_option(),
          executor: Executor = typer.Option(Executor.local.value, help="where batches run: "
                                            f"local, or ray ({RAY_NOTE})"),
          address: Optional[str] = address_option(),
          save_controllers: bool = typer.Option(False, help="store each best controller (for "
                                                "`render --landscape`)")):
    """Train a controller for every selected morphology (the paper's AFPO by default).

    Stores each morphology's best fitness and fitness trajectory.

    Resumable: rerun the same command after an interruption; a different configuration on the
    same directory is refused, and so is a non-empty directory that holds no sweep.
    """
    from evo.landscape import records
    from evo.landscape.sweep import SweepConfig, run_sweep, select_ids
    from voxtaichi.runtime import check_names
    try:                                     # every option is checked before any work
        config = SweepConfig(grid=grid, trainer=trainer, generations=generations, pop_size=pop,
                             seed=seed, task=task, precision=precision.value, arch=arch.value,
                             batch_size=batch_size,
                             chunk_size=chunk_size, save_controllers=save_controllers,
                             ids=ids_from_file(ids, grid), sample=sample or None, limit=limit,
                             shard=_shard(shard))
        check_names(config.arch, config.precision)
        select_ids(config)
        records.check_output_dir(out)
    except user_errors() as err:
        fail(str(err))
    note(f"sweep: checking what is stored, then timing one batch to estimate the cost "
         f"({runtime.compile_note()}) ...")
    with long_run():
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

