"""analyze robustness: champions re-evaluated under round-off perturbations."""

import numpy as np
import pytest

import voxtaichi
from analysis import robustness
from analysis.landscape import load, true_fitness
from analysis.inputs import read_runs
from evo.mlp import init_weights
from fake_coopt import write_fake_study
from voxtaichi.morphology import bodies_from_ids, enumerate_viable

IDS = enumerate_viable("2x2")[[5, 40, 90]]


@pytest.fixture(scope="module")
def controllers():
    return init_weights(np.random.default_rng(0), 3, "2x2") * 8.0


def test_column_zero_is_the_stored_controller(controllers):
    values = robustness.perturbed_fitness(IDS, "2x2", controllers, n=2, scale=0.0)
    again = voxtaichi.evaluate_mlp(bodies_from_ids(IDS, "2x2"), controllers)["fitness"]
    np.testing.assert_array_equal(values[:, 0], again)
    np.testing.assert_array_equal(values, np.repeat(values[:, :1], 3, axis=1))  # scale 0: no change


def test_perturbations_follow_each_controller_not_the_batch(controllers):
    both = robustness.perturbed_fitness(IDS, "2x2", controllers, n=3)
    alone = robustness.perturbed_fitness(IDS[2:], "2x2", controllers[2:], n=3)
    np.testing.assert_array_equal(both[2], alone[0])


def test_numbers_on_a_study(tmp_path):
    land_dir, dirs = write_fake_study(tmp_path, generations=6, runs=2, control_bodies=1)
    land = load(land_dir)
    T = true_fitness(land, read_runs(dirs).body_best()).fitness
    numbers = robustness.robustness_numbers(land, T, dirs, n=2)
    assert set(numbers["groups"]) == {"afpo", "map-elites", "mip", "control-only"}
    for group, entry in numbers["groups"].items():
        rows = [i for i in numbers["individuals"] if i["group"] == group]
        assert entry["n"] == len(rows)
        assert entry["mean_upward_bias"] == pytest.approx(np.mean([i["stored"] - i["median"] for i in rows]))
        assert all(i["low"] <= i["median"] <= i["high"] for i in rows)


def _body(rank, low, high):
    return {"rank": rank, "low": low, "high": high}


def test_ties_are_flagged_only_between_adjacent_ranks():
    bodies = robustness.mark_ties([_body(1, -2.0, -1.0), _body(2, -1.5, -1.2), _body(5, -1.4, -1.3)])
    assert bodies[0]["ties_next_within_noise"]            # ranks 1 and 2 overlap
    assert not bodies[1]["ties_next_within_noise"]        # ranks 2 and 5 overlap, but 3 and 4 lie between
    text = robustness.top_ties_text({"top_bodies": bodies, "top_ranks_without_controller": [3, 4]})
    assert text.startswith("#1-#2 tie within the noise") and "#3, #4: no stored controller" in text
