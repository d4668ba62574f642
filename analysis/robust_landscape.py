"""A landscape of medians: each body's stored controller re-run under round-off perturbations.

A swept value is one episode of a body's best controller, itself the best of thousands of
chaotic draws. This landscape gives each body, as its ``best_fitness``, the median of that
controller under ``N_PERTURBATIONS`` perturbations of 1e-12 (``analysis.robustness``), with
the swept value in ``swept_fitness`` and the spread in ``perturbed_low`` and
``perturbed_high``. The analyses read it as they read a swept landscape; `analyze compare`
against its source says how much of the ranking survives.

Like `analysis.robustness` it runs the simulator: 17 episodes a body. It writes chunk by chunk,
as the source is chunked, so a killed run resumes at its first missing chunk with the same
values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from analysis.landscape import load
from analysis.robustness import N_PERTURBATIONS, RELATIVE_PERTURBATION, perturbed_fitness
from evo.landscape import records
from evo.store import locking

BATCH_BODIES = 64  # bodies per simulator call: 17 episodes each
COLUMNS = ("swept_fitness", "perturbed_low", "perturbed_high")


def robust_manifest(directory, n: int, scale: float) -> dict:
    """What a robust landscape of `directory` records: its source and the perturbations."""
    landscape = load(directory)
    if landscape.is_updated or landscape.manifest.get("kind") == "robust":
        raise records.LandscapeFileError(f"{directory}: a {landscape.manifest.get('kind')} landscape; "
                                         "give the swept one, whose controllers are stored")
    if records.WEIGHTS not in records.column_names(directory):
        raise records.LandscapeFileError(f"{directory}: no stored controllers (sweep with "
                                         "--save-controllers)")
    expected = landscape.manifest.get("n_morphologies", len(landscape))
    if len(landscape) < expected:
        raise records.LandscapeFileError(f"{directory}: {len(landscape):,} of {expected:,} bodies "
                                         "swept; finish the sweep first")
    return {"kind": "robust", "grid": landscape.grid, "task": landscape.task,
            "n_morphologies": len(landscape),
            "perturbation": {"n": n, "relative": scale, "seed": 0},
            "source": {"landscape": str(directory), "manifest": landscape.manifest},
            "rule": "best_fitness: the median of the stored controller under the perturbations"}


def robust_chunk(table: pa.Table, grid: str, task: str, n: int, scale: float) -> tuple[pa.Table, float]:
    """A source chunk with best_fitness replaced by the medians (the controllers dropped), and
    the largest |re-evaluated - stored| of its unperturbed re-runs."""
    ids = table["morphology_id"].to_numpy()
    weights = np.stack([np.asarray(w, np.float64) for w in table[records.WEIGHTS].to_pylist()])
    values = np.concatenate([perturbed_fitness(ids[k:k + BATCH_BODIES], grid, weights[k:k + BATCH_BODIES],
                                               n, scale, task=task)
                             for k in range(0, len(ids), BATCH_BODIES)])
    swept = table["best_fitness"].to_numpy()
    perturbed = values[:, 1:]
    table = table.drop_columns([records.WEIGHTS])
    table = table.set_column(table.schema.get_field_index("best_fitness"), "best_fitness",
                             pa.array(np.median(perturbed, axis=1), pa.float64()))
    for name, column in zip(COLUMNS, (swept, perturbed.min(axis=1), perturbed.max(axis=1))):
        table = table.append_column(name, pa.array(column, pa.float64()))
    return table, float(np.abs(values[:, 0] - swept).max())


def write_robust_landscape(directory, out_dir, n: int = N_PERTURBATIONS,
                           scale: float = RELATIVE_PERTURBATION,
                           log: Callable[[str], None] | None = None) -> dict:
    """Writes (or resumes) the robust landscape of a swept `directory` into `out_dir`.

    Returns:
        The manifest, with ``n_chunks_written`` (0: it was complete) and
        ``max_reevaluation_difference``: the largest |re-run - stored| of the unperturbed
        controllers of those chunks (0 where the sweep's arch and precision are matched: every
        stored value reproduces).

    Raises:
        LandscapeFileError: if the source holds no controllers, or out_dir holds anything but a
            robust landscape of the same source and perturbations.
        DirectoryLockedError: if another process is writing out_dir.
    """
    manifest = robust_manifest(directory, n, scale)
    out_dir = Path(out_dir)
    records.check_output_dir(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with locking.hold_directory(out_dir, "landscape robust", log):
        stored = records.read_manifest(out_dir)
        if stored is None:
            records.write_manifest(out_dir, manifest)
        elif {k: stored.get(k) for k in manifest} != manifest:
            raise records.LandscapeFileError(
                f"{out_dir}: a landscape of another source or other perturbations; write this one "
                "into a new directory")
        done = {(lo, hi) for lo, hi, _ in records.chunk_files(out_dir)}
        task, worst, written = manifest["task"]["name"], 0.0, 0
        chunks = records.chunk_files(directory)
        for k, (lo, hi, path) in enumerate(chunks, 1):
            if (lo, hi) in done:
                continue
            table = records.read_chunks([path], records.check_chunk(path).names)
            table, difference = robust_chunk(table, manifest["grid"], task, n, scale)
            records.write_table_atomic(table, out_dir / records.chunk_name(lo, hi))
            worst, written = max(worst, difference), written + 1
            if log:
                log(f"chunk {k} of {len(chunks)}: bodies {lo}..{hi - 1}")
    return {**manifest, "n_chunks_written": written, "max_reevaluation_difference": worst}
