"""Checks that a landscape's stored controllers reproduce its stored fitness when re-run.

A landscape is only a dataset if its values transfer: anyone holding the controllers can
re-evaluate them, on another machine or in another process, and get the same numbers.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from evo.evaluators import (Evaluator, check_evaluator_version, evaluator_name, evaluator_version,
                            on_task, resolve_evaluator, stored_task)
from evo.landscape import records
from voxtaichi.morphology import bodies_from_ids


def reevaluate_landscape(directory, sample: int | None = 20, seed: int = 0, top: bool = True,
                         evaluate: Evaluator | None = None, precision: str | None = None,
                         arch: str = "cpu") -> pd.DataFrame:
    """Re-evaluates stored best controllers of a landscape.

    Args:
        directory: a landscape swept with ``--save-controllers``.
        sample: how many bodies (None: all).
        seed: picks the sample when ``top`` is False.
        top: take the ``sample`` bodies of highest ``best_fitness`` (else a seeded sample).
        evaluate: the evaluator (default: voxtaichi.evaluate_mlp).
        precision: of the re-evaluation (None: the sweep's own).
        arch: of the re-evaluation. A sweep run on another arch (a GPU) is not expected to
            agree to the bit; the table's ``attrs`` name both, so a caller can say so.

    Returns:
        One row per body: ``morphology_id``, ``stored`` and ``reevaluated`` fitness,
        ``difference`` (reevaluated - stored); ``attrs``: ``stored_arch``,
        ``stored_precision``, ``arch``, ``precision``.

    Raises:
        LandscapeFileError: if the landscape holds no controllers.
        EvaluatorVersionError: if the sweep was computed by another evaluator version.
    """
    manifest = records.read_manifest(directory) or {}
    if manifest.get("kind") == "sweep" and manifest.get("evaluator") == evaluator_name(evaluate):
        check_evaluator_version(manifest, evaluator_version(evaluate), directory)
    stored_config = manifest.get("config", {})
    precision = precision or stored_config.get("precision", "f64")
    frame = records.load_landscape(directory, columns=["morphology_id", "grid", "best_fitness",
                                                       records.WEIGHTS])
    if frame.empty:
        raise records.LandscapeFileError(f"{directory}: the landscape is empty")
    if sample is not None and sample < len(frame):
        if top:
            frame = frame.sort_values("best_fitness", ascending=False, kind="stable").head(sample)
        else:
            rows = np.sort(np.random.default_rng(seed).choice(len(frame), sample, replace=False))
            frame = frame.iloc[rows]
    weights = np.stack([np.asarray(w, np.float64) for w in frame[records.WEIGHTS]])
    bodies = bodies_from_ids(frame["morphology_id"].to_numpy(), str(frame["grid"].iloc[0]))
    task = stored_task(manifest)["name"]          # the task the sweep trained on
    fitness = np.asarray(on_task(resolve_evaluator(evaluate), task)(
        bodies, weights, precision=precision, arch=arch)["fitness"], np.float64)
    stored = frame["best_fitness"].to_numpy()
    table = pd.DataFrame({"morphology_id": frame["morphology_id"].to_numpy(), "stored": stored,
                          "reevaluated": fitness, "difference": fitness - stored})
    table.attrs.update(stored_arch=stored_config.get("arch", "cpu"), arch=arch,
                       stored_precision=stored_config.get("precision", "f64"), precision=precision)
    return table
