"""analysis.learning: learning arms against plain ones, their episodes, and what the figure draws."""

import itertools
import json

import numpy as np
import pytest
from scipy import stats

from analysis import figures, report
from analysis.coopt_queries import true_fitness
from analysis.inputs import newborn
from evo.coopt import records as rec
from evo.coopt.algorithms import CooptConfig
from evo.coopt.driver import run_coopt
from evo.coopt.learning import Learning
from evo.landscape import records as landscape_records
from fake_coopt import ToyEvaluator, write_fake_landscape, write_fake_records

GRID, GENERATIONS, POP, RUNS = "2x2", 12, 6, 3


@pytest.fixture(scope="module")
def arms(tmp_path_factory):
    root = tmp_path_factory.mktemp("learning")
    land = write_fake_landscape(root / "landscape", GRID)
    frame = landscape_records.load_landscape(land, columns=["morphology_id", "best_fitness"])
    ids, values = frame.morphology_id.to_numpy(), frame.best_fitness.to_numpy()
    plain = write_fake_records(root / "afpo", "afpo", ids, values, GRID, GENERATIONS, pop=POP, runs=RUNS)
    budget = POP + (GENERATIONS - 1) * (POP + 1)          # the plain arm's episodes per run
    dirs = [plain]
    for mode in ("lamarckian", "baldwinian"):
        config = CooptConfig("afpo", grid=GRID, pop_size=POP, generations=200, n_runs=RUNS,
                             learning=Learning("es", 2, inheritance=mode, pop_size=2),
                             budget_episodes=budget)
        run_coopt(config, root / mode, evaluate=ToyEvaluator(ids, values), episodes_per_s=1.0,
                  progress=False, log=lambda _: None)
        dirs.append(root / mode)
    return root, land, dirs, budget


def test_arms_and_their_episodes(arms, tmp_path):
    _, land, dirs, budget = arms
    drawn = {}
    save = figures.save
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "save", lambda fig, path: (drawn.__setitem__(path.name, fig), save(fig, path))[1])
        result = report.analyze("learning", land, dirs, tmp_path)
    numbers = json.loads((tmp_path / "learning.json").read_text())
    assert list(numbers["arms"]) == ["afpo", "afpo + es:2 lamarckian", "afpo + es:2 baldwinian"]
    plain = numbers["arms"]["afpo"]
    assert plain["learning"] is None and plain["episodes_per_run"] == {"mean": budget, "min": budget, "max": budget}
    for name, d in zip(numbers["arms"], dirs):
        entry, pool = numbers["arms"][name], rec.load_pool(d)
        spent = pool.groupby("run")["episodes"].sum() if "episodes" in pool else pool[newborn(pool)].groupby("run").size()
        assert entry["episodes_per_run"]["max"] == spent.max() <= budget and entry["n_runs"] == RUNS
        kids = pool[(pool.mutation == "body") & (pool.generation >= 1) & newborn(pool)]
        assert entry["n_body_mutants"] == len(kids) > 0
        inputs = report.open_inputs(land, dirs, tmp_path / "cache")
        landscape, T = inputs.landscape, inputs.T
        expected = stats.spearmanr(true_fitness(landscape, T, kids.body_id), kids.fitness).statistic
        assert entry["spearman_with_T_after"] == pytest.approx(expected, abs=1e-12)
        assert entry["champions"]["n_runs"] == RUNS
        assert 0 <= entry["counterfactual_accuracy_body"] <= 1
        # every generation 1..GENERATIONS-1 of every run is replayed, and reproduces the records
        generations = pool.groupby("run")["generation"].max().sum()
        assert entry["replay_check"] == {"generations": generations, "reproduced": generations}
    learned = numbers["arms"]["afpo + es:2 lamarckian"]
    assert learned["fitness_change_before_learning"] <= learned["fitness_change_observed"]
    # the figure: one panel per arm, grey points before learning only where the arm learns
    fig = drawn["learning-body-mutants.png"]
    assert [ax.get_title() for ax in fig.axes] == list(numbers["arms"])
    for ax, name in zip(fig.axes, numbers["arms"]):
        sizes = [len(c.get_offsets()) for c in ax.collections]
        assert sizes == [numbers["n_shown_mutants"][name]] * (1 if name == "afpo" else 2)
    assert result.figures == [tmp_path / "learning-body-mutants.png"]
    checked = sum(e["replay_check"]["generations"] for e in numbers["arms"].values())
    assert f"{checked:,} of {checked:,} generations checked reproduce the records" in result.summary


def _permutation_p(x, y) -> float:
    """Two-sided p of x's midrank sum over every split of the pooled values, listed one by one
    (the runs' values tie, so scipy's exact test, which assumes no ties, does not apply)."""
    ranks = stats.rankdata(np.r_[x, y])
    sums = np.array([ranks[list(split)].sum() for split in itertools.combinations(range(len(ranks)), len(x))])
    observed = ranks[:len(x)].sum()
    return min(1.0, 2 * min(np.mean(sums <= observed + 1e-9), np.mean(sums >= observed - 1e-9)))


def test_learning_arms_are_tested_against_their_plain_arm_run_by_run(arms, tmp_path):
    _, land, dirs, _ = arms
    report.analyze("learning", land, dirs, tmp_path)
    numbers = json.loads((tmp_path / "learning.json").read_text())
    plain = numbers["arms"]["afpo"]
    assert "vs_plain" not in plain
    for name in ("afpo + es:2 lamarckian", "afpo + es:2 baldwinian"):
        entry = numbers["arms"][name]
        for key, values in (("counterfactual_accuracy_body", lambda e: e["run_counterfactual_accuracy_body"]),
                            ("champion_true_fitness", lambda e: e["champions"]["champion_true_fitness"])):
            x, y = np.asarray(values(plain), float), np.asarray(values(entry), float)
            assert len(x) == len(y) == RUNS
            test = entry["vs_plain"][key]
            assert (test["a"], test["b"], test["n_a"], test["n_b"]) == ("afpo", name, RUNS, RUNS)
            assert test["method"] == "exact"
            assert test["p_value"] == pytest.approx(_permutation_p(x, y))
        assert all(0 <= a <= 1 for a in entry["run_counterfactual_accuracy_body"])
        # the plain arm over only the generations the learning arm reached
        reached = len(entry["counterfactual_accuracy_body_by_generation"])
        assert reached < len(plain["counterfactual_accuracy_body_by_generation"])
        early = [a for a in plain["counterfactual_accuracy_body_by_generation"][:reached] if a is not None]
        assert entry["vs_plain"]["plain_accuracy_body_same_generations"] == pytest.approx(np.mean(early))


def test_all_runs_it_only_with_learning_records(arms, tmp_path):
    _, land, dirs, _ = arms
    results, skipped, _ = report.analyze("all", land, dirs, tmp_path / "with", cache_dir=tmp_path / "cache")
    assert "learning" in [r.name for r in results]
    results, skipped, _ = report.analyze("all", land, dirs[:1], tmp_path / "without", cache_dir=tmp_path / "cache")
    assert "learning" not in [r.name for r in results] and "learning" not in skipped
    with pytest.raises(ValueError, match="no co-optimization records with --learning"):
        report.analyze("learning", land, dirs[:1], tmp_path / "one")
    assert np.isfinite(json.loads((tmp_path / "with" / "learning.json").read_text())["near_optimal_threshold"])
