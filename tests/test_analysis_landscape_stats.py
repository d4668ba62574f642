"""ranking, distribution and ruggedness against brute force on 2x2 and hand-made values."""

import json

import networkx as nx
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis import graph as mg, landscape as ls, landscape_stats as lst
from fake_coopt import write_fake_landscape
from test_analysis_graph import _brute_graph


@pytest.fixture(scope="module")
def land(tmp_path_factory):
    return ls.load(write_fake_landscape(tmp_path_factory.mktemp("land") / "l", "2x2", generations=9, seed=4))


def test_ranking_matches_scipy_on_each_subset(land, tmp_path):
    m = land.load_trajectories()
    result = lst.ranking(land, tmp_path)
    numbers = result.numbers
    assert numbers["n_generations"] == 9 and numbers["n_bodies_in"] == {
        "top_100": 112, "top_50": 56, "top_5": 6, "top_1": 2}
    final = m[:, -1].astype(float)
    for key, fraction in (("top_100", 1.0), ("top_50", 0.5)):
        rows = np.argsort(-final, kind="stable")[:numbers["n_bodies_in"][key]]
        want = [stats.spearmanr(m[rows, k], m[rows, -1]).statistic for k in range(9)]
        assert np.allclose(numbers["spearman"][key], want)
    assert numbers["spearman"]["top_100"][-1] == pytest.approx(1.0)
    rho = np.asarray(numbers["spearman"]["top_100"])
    start = numbers["stays_above_0_9_from"]["top_100"] - 1
    assert np.all(rho[start:] >= 0.9) and (start == 0 or rho[start - 1] < 0.9)
    saved = json.loads(result.write_json(tmp_path).read_text())
    assert len(saved["spearman"]["top_50"]) == 9 and (tmp_path / "ranking.png").stat().st_size > 10_000
    for key in ("top_5", "top_1"):  # 6 and 2 bodies: no curve, and the reason
        assert saved["spearman"][key] is None and saved["stays_above_0_9_from"][key] is None
        assert saved["no_curve_reason"][key] == "too few bodies (n < 10)"
    assert saved["no_curve_reason"]["top_50"] is None
    assert "top 5% (6 bodies), top 1% (2 bodies): too few bodies for a Spearman curve (n < 10)" in result.summary


def test_ranking_flat_region_hand_made():
    m = np.array([[i, 9 - i, i, i] for i in range(10)], float)
    n = lst.ranking_numbers(m, fractions=(1.0,))
    assert n["spearman"]["top_100"] == pytest.approx([1.0, -1.0, 1.0, 1.0])
    assert n["stays_above_0_9_from"]["top_100"] == 3
    assert lst.ranking_numbers(m[:, 2:], fractions=(1.0,))["stays_above_0_9_from"]["top_100"] == 1


def test_ranking_refuses_a_curve_for_too_few_bodies(tmp_path):
    """The top 1% of 112 bodies is 2 bodies, whose correlation can only be +-1: no curve."""
    m = np.array([[i, 9 - i, i, i] for i in range(9)], float)
    n = lst.ranking_numbers(m, fractions=(1.0,))
    assert n["spearman"]["top_100"] is None and n["stays_above_0_9_from"]["top_100"] is None
    assert n["no_curve_reason"]["top_100"] == "too few bodies (n < 10)" and n["min_bodies"] == 10
    assert lst.ranking_text(n).endswith("top 100% (9 bodies): too few bodies for a Spearman curve (n < 10).")
    assert "never" not in lst.ranking_text(n)
    assert lst.plot_ranking(n, tmp_path / "r.png").stat().st_size > 5_000


def test_distribution_matches_pandas(land, tmp_path):
    result = lst.distribution(land, tmp_path)
    n = result.numbers
    frame = pd.DataFrame({"f": land.initial, "a": land.n_active, "v": land.n_active + land.n_passive})
    assert n["n_bodies"] == 112 and n["max"] == frame.f.max() and n["mean"] == pytest.approx(frame.f.mean())
    assert n["n_nonfunctional"] == int((frame.f < -4.4).sum())
    assert n["functional"]["median"] == pytest.approx(frame.f[frame.f >= -4.4].median())
    assert sum(n["histogram"]["counts"]) == 112
    for a, group in frame.groupby("a"):
        assert n["by_n_active"][a]["count"] == len(group) and n["by_n_active"][a]["max"] == group.f.max()
    assert {k: v["count"] for k, v in n["by_active_share"].items()} == {"3/4": 64, "1/1": 48}
    assert [p.name for p in result.figures] == ["distribution.png", "distribution-by-actuators.png"]


def _bodies(fitness_by_active: dict) -> tuple[list, list, list]:
    """(fitness, n_active, n_passive) with one passive voxel per body."""
    f, a = [], []
    for active, values in fitness_by_active.items():
        f += list(values)
        a += [active] * len(values)
    return f, a, [1] * len(f)


def test_distribution_needs_functional_bodies_before_judging_actuators():
    """One functional body cannot show that actuators do not decide fitness."""
    n = lst.distribution_numbers(*_bodies({3: [-4.9] * 30 + [-2.0], 4: [-4.8] * 30}))
    decide = n["actuators_decide"]
    assert decide["n_functional"] == 1 and decide["by_n_active"]["overlap"] is None
    assert decide["by_n_active"]["reason"] == "too few functional bodies (1 < 20)"
    text = lst.actuators_text(decide)
    assert "cannot say" in text and "at least 20 needed" in text and "Neither" not in text


def test_distribution_judges_actuators_by_overlapping_groups():
    rng = np.random.default_rng(0)
    wide = _bodies({3: rng.uniform(-4, -1, 15), 4: rng.uniform(-3.5, -0.5, 15)})
    decide = lst.distribution_numbers(*wide)["actuators_decide"]
    assert decide["by_n_active"] == {"groups_used": {"3": 15, "4": 15}, "overlap": True, "reason": None}
    assert lst.actuators_text(decide).startswith("Neither the number nor the share")
    apart = lst.distribution_numbers(*_bodies({3: rng.uniform(-4, -3, 15), 4: rng.uniform(-2, -1, 15)}))
    text = lst.actuators_text(apart["actuators_decide"])
    assert apart["actuators_decide"]["by_n_active"]["overlap"] is False and "number of actuators separates" in text
    small = lst.distribution_numbers(*_bodies({3: rng.uniform(-4, -1, 25), 4: rng.uniform(-4, -1, 5)}))
    assert small["actuators_decide"]["by_n_active"]["reason"] == "fewer than 2 groups of at least 10 functional bodies"


def test_distribution_hand_made():
    n = lst.distribution_numbers([-5.0, -4.0, -2.0, 1.0], [3, 3, 4, 3], [0, 1, 0, 3])
    assert n["n_nonfunctional"] == 1 and n["functional"]["mean"] == pytest.approx(-5 / 3)
    assert n["by_n_active"][4] == {"count": 1, "mean": -2.0, "median": -2.0, "q25": -2.0, "q75": -2.0,
                                   "min": -2.0, "max": -2.0}
    assert set(n["by_active_share"]) == {"1/2", "3/4", "1/1"}


def test_ruggedness_matches_networkx(land, tmp_path):
    result = lst.ruggedness(land, tmp_path)
    n = result.numbers
    brute = _brute_graph((2, 2))
    f = dict(zip(land.ids.tolist(), land.initial))
    lm = {b for b in brute if all(f[m] <= f[b] for m in brute[b])}
    top, bottom = max(f.values()), min(f.values())
    near_lm = {b for b in lm if f[b] >= bottom + 0.85 * (top - bottom)}
    glob = {b for b in brute if f[b] == top}

    def mean_to(targets):
        d = nx.multi_source_dijkstra_path_length(brute, targets)
        return np.mean([d[b] for b in brute])

    assert n["n_local_maxima"] == len(lm)
    assert n["mean_distance_to_nearest_local_max"] == pytest.approx(mean_to(lm))
    assert n["mean_distance_to_global_max"] == pytest.approx(mean_to(glob))
    assert n["mean_distance_to_near_optimal_local_max"] == pytest.approx(mean_to(near_lm))
    assert n["near_optimal_local_max_threshold"] == pytest.approx(bottom + 0.85 * (top - bottom))
    assert n["near_optimal_threshold"] == pytest.approx(bottom + 0.7 * (top - bottom))
    assert n["n_near_optimal"] == sum(v >= bottom + 0.7 * (top - bottom) for v in f.values())
    assert n["n_edges_directed"] == 2 * brute.number_of_edges()


def test_ruggedness_hand_made_values():
    """One local maximum at the top body: all distances are to that body."""
    g = mg.morphology_graph("2x2")
    best = 17
    f = -mg.bfs_distances(g, [best]).astype(float)   # fitness falls with distance: one peak
    n, d = lst.ruggedness_numbers(g, f)
    assert n["n_local_maxima"] == 1 and n["global_max_ids"] == [int(g.ids[best])]
    assert n["mean_distance_to_nearest_local_max"] == n["mean_distance_to_global_max"] == pytest.approx(-f.mean())
    assert n["n_near_optimal_local_maxima"] == 1


def test_graph_analyses_refuse_a_partial_landscape(land, tmp_path):
    part = ls.Landscape(land.ids[:50], "2x2", land.initial[:50], land.n_active[:50], land.n_passive[:50])
    with pytest.raises(ValueError, match="every viable 2x2 body; the landscape has 50 of 112"):
        lst.ruggedness(part, tmp_path)


def test_a_task_of_another_horizon_moves_the_functional_threshold():
    """Standing still costs 0.05 per control step: -5 over Walker-v0's 100, -10 over a
    1,000-step task's 200, so what counts as moving follows the task."""
    from analysis.stats import t_support, walks_from

    assert walks_from("Walker-v0") == -4.4 and walks_from(None) == -4.4
    assert walks_from({"name": "ObstacleTraverser-v1", "version": 1}) == pytest.approx(-9.4)
    fitness = [-10.0, -9.0, -5.0, -4.0]
    walker = lst.distribution_numbers(fitness, [3, 3, 3, 3], [0, 0, 0, 0])
    longer = lst.distribution_numbers(fitness, [3, 3, 3, 3], [0, 0, 0, 0],
                                      nonfunctional_below=walks_from("ObstacleTraverser-v1"))
    assert (walker["n_nonfunctional"], longer["n_nonfunctional"]) == (3, 1)
    assert longer["nonfunctional_below"] == pytest.approx(-9.4)
    moving = np.full(30, -9.0)                     # every body moves on the longer task only
    assert t_support(moving, "ObstacleTraverser-v1") is None
    assert t_support(moving)["n_walking"] == 0
