"""analysis.grad_summary: the AFPO side of `grad compare` is the sweep's trainer, tables and figures."""

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from analysis.grad_summary import afpo_curves, plot_budget_curves, summary_table
from evo.landscape.sweep import SweepConfig, run_sweep
from evo.trainers.afpo import AFPOConfig
from evo.grad_compare import compare
from evo.trainers.gradient import GradConfig
from test_grad_cli import _check_figure
from voxtaichi.morphology import bodies_from_ids

WALKER = 1462953        # 3,3,3/3,0,3/3,0,3


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    run_sweep(SweepConfig(grid="3x3", ids=(WALKER,), generations=3, pop_size=2, seed=4), out,
              progress=False, log=lambda line: None, calibrate_first=False)
    report = compare(bodies_from_ids(np.array([WALKER]), "3x3"), [WALKER], seed=4,
                     afpo=AFPOConfig(pop_size=2, generations=2), grad=GradConfig(open_loop=True, lr=0.1))
    return out, report


def _sweep_trajectory(directory, body_id):
    """The sweep's stored best-so-far curve and best fitness of one body, read straight from
    its parquet part files (not through evo.landscape.records)."""
    table = pd.concat([pq.read_table(f).to_pandas() for f in sorted(directory.glob("part-*.parquet"))])
    row = table.set_index("morphology_id").loc[body_id]
    return np.asarray(row["fitness_per_generation"], np.float64), float(row["best_fitness"])


def test_compare_runs_the_sweeps_afpo(study):
    out, report = study
    steps, best = afpo_curves(out, [WALKER])[WALKER]
    stored, stored_best = _sweep_trajectory(out, WALKER)
    # pop 2, 1 newcomer, 3 generations: the initial 2 episodes, then 2 offspring + 1 newcomer a generation
    np.testing.assert_array_equal(steps, [2 * 500, (2 + 3) * 500, (2 + 2 * 3) * 500])
    np.testing.assert_array_equal(best, stored)              # the curve is the stored one
    assert best[-1] == np.float32(stored_best) and np.all(np.diff(best) >= 0)
    # grad compare's AFPO at the same seed and budget (2 generations) is the sweep's trainer:
    # its curve is the sweep's first 2 generations, at the same env steps
    afpo = report["bodies"][0]["afpo"]
    np.testing.assert_array_equal(afpo["env_steps"], steps[:2])
    np.testing.assert_array_equal(np.float32(afpo["best_fitness"]), stored[:2])


def _report(ids, config, afpo, grad):
    """A hand-made `grad compare` report: per body (afpo best, afpo env steps), (grad best,
    re-evaluated, grad env steps)."""
    bodies = [[[3, 3, 3], [3, 0, 3], [3, 0, 3]], [[0, 4, 4], [3, 3, 0], [1, 0, 0]]]
    return {"config": {"grad": config}, "bodies": [
        dict(morphology_id=i, body=b, afpo_best=a[0],
             afpo=dict(env_steps=a[1], best_fitness=[a[0] - 1, a[0]]),
             grad_best=g[0], grad_best_reevaluated=g[1],
             grad=dict(env_steps=g[2], best_fitness=[g[0] - 1, g[0]]))
        for i, b, a, g in zip(ids, bodies, afpo, grad)]}


def test_summary_table_of_hand_made_reports():
    ids = [11, 22]
    open_loop = _report(ids, dict(open_loop=True, truncate=0, lr=0.1),
                        afpo=[(-3.0, [1000, 2500]), (-4.0, [1000, 2500])],
                        grad=[(-2.5, -2.75, [500, 2400]), (-3.5, -3.25, [500, 2450])])
    mlp = _report(ids, dict(open_loop=False, truncate=25, lr=0.01),
                  afpo=[(-9.0, [1, 2]), (-9.0, [1, 2])],           # only the first report's AFPO is used
                  grad=[(-1.0, -1.5, [700, 2300]), (-2.0, -2.25, [800, 2200])])
    long_afpo = {11: (np.array([1000, 2500, 4000]), np.array([-3.0, -2.0, -1.25])),
                 22: (np.array([1000, 2500, 4000]), np.array([-4.0, -4.0, -3.5]))}
    screen = pd.DataFrame(dict(morphology_id=[22, 11], fitness=[-4.5, -3.37]))
    table = summary_table([open_loop, mlp], long_afpo, "AFPO, 300 generations", screen)
    methods = ["AFPO (same budget)", "gradient, open loop (lr 0.1)", "gradient, MLP, truncated 25 (lr 0.01)",
               "AFPO, 300 generations", "best travelling wave (no training)"]
    expected = pd.DataFrame(dict(
        morphology_id=[11] * 5 + [22] * 5,
        body=["3,3,3/3,0,3/3,0,3"] * 5 + ["0,4,4/3,3,0/1,0,0"] * 5,
        method=methods * 2,
        # AFPO's last env step; the gradient's; the long sweep's; 12 gaits x 500 steps
        env_steps=[2500, 2400, 2300, 4000, 6000, 2500, 2450, 2200, 4000, 6000],
        # afpo_best; the gradient's re-evaluated best (not grad_best); the long run's last; the screen's
        fitness=[-3.0, -2.75, -1.5, -1.25, -3.37, -4.0, -3.25, -2.25, -3.5, -4.5]))
    pd.testing.assert_frame_equal(table, expected, check_dtype=False)
    with pytest.raises(ValueError, match="different bodies"):
        summary_table([open_loop, _report([11, 33], dict(open_loop=True, truncate=0, lr=0.1),
                                          [(0.0, [1])] * 2, [(0.0, 0.0, [1])] * 2)])


def test_summary_table_and_figure(study, tmp_path):
    out, report = study
    stored, _ = _sweep_trajectory(out, WALKER)
    screen = pd.DataFrame(dict(morphology_id=[WALKER], fitness=[-3.37]))
    table = summary_table([report], afpo_curves(out, [WALKER]), "AFPO, 3 generations", screen)
    long_row = table.set_index("method").loc["AFPO, 3 generations"]
    assert long_row.env_steps == (2 + 2 * 3) * 500 and long_row.fitness == stored[-1]
    plot_budget_curves([report], tmp_path / "f.png", afpo_curves(out, [WALKER]), "AFPO, 3 generations", screen)
    _check_figure(tmp_path / "f.png")
    with pytest.raises(ValueError, match="gait screen has no result"):
        summary_table([report], screen=screen.assign(morphology_id=[93]))
    with pytest.raises(ValueError, match="no result for morphology ids \\[93\\]"):
        afpo_curves(out, [93])
    with pytest.raises(ValueError, match="holds no sweep"):
        afpo_curves(tmp_path, [WALKER])
