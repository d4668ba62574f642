"""analysis.grad_summary: the AFPO side of `grad compare` is the sweep's trainer, tables and figures."""

import numpy as np
import pandas as pd
import pytest

from analysis.grad_summary import afpo_curves, plot_budget_curves, summary_table
from evo.landscape.sweep import SweepConfig, run_sweep
from evo.trainers.afpo import AFPOConfig
from evo.trainers.gradient import GradConfig, compare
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


def test_compare_runs_the_sweeps_afpo(study):
    out, report = study
    steps, best = afpo_curves(out, [WALKER])[WALKER]
    afpo = report["bodies"][0]["afpo"]
    assert steps[0] == afpo["env_steps"][0] == 2 * 500                 # the initial population
    assert steps[1] == afpo["env_steps"][1] == (2 + 3) * 500           # + 1 generation
    assert best[1] == np.float32(afpo["best_fitness"][1])               # same seed stream, same fitness
    assert np.all(np.diff(best) >= 0) and len(best) == 3 and steps[-1] == (2 + 2 * 3) * 500


def test_summary_table_and_figure(study, tmp_path):
    out, report = study
    screen = pd.DataFrame(dict(morphology_id=[WALKER], fitness=[-3.37]))
    table = summary_table([report], afpo_curves(out, [WALKER]), "AFPO, 3 generations", screen)
    assert list(table.method) == ["AFPO (same budget)", "gradient, open loop (lr 0.1)", "AFPO, 3 generations",
                                  "best travelling wave (no training)"]
    assert table.fitness.iloc[1] == report["bodies"][0]["grad_best_reevaluated"]
    assert table.env_steps.iloc[0] == table.env_steps.iloc[1] == 2500
    plot_budget_curves([report], tmp_path / "f.png", afpo_curves(out, [WALKER]), "AFPO, 3 generations", screen)
    _check_figure(tmp_path / "f.png")
    with pytest.raises(ValueError, match="gait screen has no result"):
        summary_table([report], screen=screen.assign(morphology_id=[93]))
    with pytest.raises(ValueError, match="no result for morphology ids \\[93\\]"):
        afpo_curves(out, [93])
    with pytest.raises(ValueError, match="holds no sweep"):
        afpo_curves(tmp_path, [WALKER])
