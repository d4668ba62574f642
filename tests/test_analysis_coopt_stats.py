"""champions, fitness-change, counterfactual, morph-only and coop-vs-control on hand-made
records whose answers are worked out by hand, and on simulated records against brute force."""

import networkx as nx
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis import coopt_numbers as cn, coopt_queries as cq, coopt_stats as cs, coopt_text as ct, graph as mg, landscape as ls
from analysis.inputs import CooptRecords
from evo.coopt import records as rec
from fake_coopt import body_best_of, champions_of, fake_run
from test_analysis_graph import _brute_graph
from voxtaichi.morphology import enumerate_viable, neighbours_of

IDS = enumerate_viable("2x2")
B1 = int(IDS[0])
B2 = int(neighbours_of(B1, "2x2")[0])
B3 = int(next(i for i in IDS if i not in neighbours_of(B1, "2x2") and i != B1))
COLUMNS = ["run", "generation", "slot", "uid", "parent_uid", "body_id", "mutation", "fitness", "age", "cell",
           "selected"]


def _landscape(values: dict, default=-4.0) -> ls.Landscape:
    """A complete 2x2 landscape (all 112 bodies) with the given fitness, `default` elsewhere."""
    f = np.array([values.get(int(i), default) for i in IDS], float)
    return ls.Landscape(IDS.copy(), "2x2", f, np.zeros(len(IDS), np.int64), np.zeros(len(IDS), np.int64))


def _pool(rows, run=0):
    frame = pd.DataFrame(rows, columns=COLUMNS[1:])
    frame.insert(0, "run", run)
    return frame


T_HAND = {B1: 1.0, B2: 3.0, B3: -1.0}


def _afpo_pool(run=0, child_fitness=0.2):
    """Two parents on B1; a body mutant to B2 (fitter in T, worse observed), a brain mutant, a
    random individual on B3. Recorded survivors {0, 4}; on T {2, 4} (see coopt_select)."""
    return _pool([
        (0, 0, 0, -1, B1, "initial", 1.0, 0, -1, True),
        (0, 1, 1, -1, B1, "initial", 0.5, 0, -1, True),
        (1, 0, 0, -1, B1, "initial", 1.0, 1, -1, True),
        (1, 1, 1, -1, B1, "initial", 0.5, 1, -1, False),
        (1, 2, 2, 0, B2, "body", child_fitness, 1, -1, False),
        (1, 3, 3, 1, B1, "brain", 0.6, 1, -1, False),
        (1, 4, 4, -1, B3, "random", -1.0, 0, -1, True),
    ], run)


def _map_elites_pool():
    """Elites uid0 (cell 0) and uid1 (cell 1); the body mutant uid2 (cell 0) loses to uid0 as
    observed but wins on T; the brain mutant uid3 (cell 1) beats uid1 as observed but ties it on
    T (same body), so uid1 stays; the random uid4 fills cell 2."""
    return _pool([
        (0, 0, 0, -1, B1, "initial", 1.0, 0, 0, True),
        (0, 1, 1, -1, B3, "initial", 0.5, 0, 1, True),
        (1, 0, 0, -1, B1, "initial", 1.0, 1, 0, True),
        (1, 1, 1, -1, B3, "initial", 0.5, 1, 1, False),
        (1, 2, 2, 0, B2, "body", 0.8, 1, 0, False),
        (1, 3, 3, 1, B3, "brain", 0.7, 1, 1, True),
        (1, 4, 4, -1, B1, "random", -1.0, 0, 2, True),
    ])


def _records(*sets):
    return CooptRecords.from_frames([dict(algorithm=a, pool=p, champions=champions_of(p),
                                          body_best=body_best_of(p)) for a, p in sets])


def test_counterfactual_afpo_hand_made():
    land = _landscape(T_HAND)
    replayed, checks = cq.replay_pool("afpo", _checked(_afpo_pool()), land.initial[land.index_of(
        _afpo_pool().body_id)], check_generations=5)
    assert replayed.tolist() == [True, True, False, False, True, False, True]
    assert checks == (1, 1)  # the recorded fitness reproduces the recorded flags
    numbers = cn.counterfactual_numbers(land, land.initial, _records(("afpo", _afpo_pool())))
    entry = numbers["algorithms"]["afpo"]
    assert entry["accuracy"].tolist() == [0.5] and entry["accuracy_body"].tolist() == [0.0]
    assert entry["recall"].tolist() == [0.0] and entry["mean_accuracy"] == 0.5
    assert entry["replay_check"] == {"generations": 1, "reproduced": 1}


def _checked(pool):
    from analysis.inputs import check_pool
    return check_pool(pool.assign(algorithm="afpo"))


def test_counterfactual_map_elites_hand_made():
    land = _landscape(T_HAND)
    numbers = cn.counterfactual_numbers(land, land.initial, _records(("map-elites", _map_elites_pool())))
    entry = numbers["algorithms"]["map-elites"]
    assert entry["accuracy"].tolist() == [0.0] and entry["accuracy_body"].tolist() == [0.0]
    assert entry["replay_check"] == {"generations": 1, "reproduced": 1}


def test_counterfactual_refuses_misplaced_elites():
    pool = _map_elites_pool()
    pool.loc[pool.generation == 1, "slot"] = [3, 1, 2, 0, 4]   # an offspring before an elite
    land = _landscape(T_HAND)
    with pytest.raises(ValueError, match="not the elites kept in generation 0"):
        cn.counterfactual_numbers(land, land.initial, _records(("map-elites", pool)))


def test_counterfactual_is_perfect_when_fitness_is_T():
    """Records whose fitness is T(body) replay to exactly the recorded fates."""
    land = _landscape({int(i): float(v) for i, v in zip(IDS, np.random.default_rng(0).normal(size=len(IDS)))})
    sets = [(a, pd.DataFrame(fake_run(a, IDS, land.initial, "2x2", 20, 5, seed=3, exact=True)).assign(run=0))
            for a in ("afpo", "mip", "map-elites")]
    numbers = cn.counterfactual_numbers(land, land.initial, _records(*sets))
    for algorithm, entry in numbers["algorithms"].items():
        assert entry["mean_accuracy"] == 1.0 and entry["mean_accuracy_body"] == 1.0, algorithm
        # generations 0..19: the selections of 1..19 replay
        assert entry["replay_check"]["reproduced"] == entry["replay_check"]["generations"] == 19


def test_counterfactual_replays_simulated_records():
    """Simulated records (the fake model, evo.selection) reproduce under their recorded fitness."""
    land = _landscape({int(i): float(v) for i, v in zip(IDS, np.random.default_rng(1).normal(size=len(IDS)))})
    sets = [(a, pd.DataFrame(fake_run(a, IDS, land.initial, "2x2", 30, 6, seed=5)).assign(run=0))
            for a in ("afpo", "mip", "map-elites")]
    numbers = cn.counterfactual_numbers(land, land.initial, _records(*sets))
    for entry in numbers["algorithms"].values():
        assert entry["replay_check"] == {"generations": 29, "reproduced": 29}  # generations 1..29
        assert 0 < entry["mean_accuracy"] < 1 and len(entry["accuracy"]) == 29


def test_fitness_change_hand_made():
    land = _landscape(T_HAND)
    recs = _records(("afpo", pd.concat([_afpo_pool(0, 0.2), _afpo_pool(1, 0.0)])))
    numbers = cn.fitness_change_numbers(land, land.initial, recs, window=1, n_resamples=100)
    entry = numbers["algorithms"]["afpo"]
    assert entry["n_runs"] == 2 and entry["n_body_offspring"] == 2 and entry["n_generations"] == 1
    assert entry["mean_observed"] == pytest.approx(-0.9) and entry["mean_true"] == pytest.approx(2.0)
    assert entry["observed"]["mean"].tolist() == pytest.approx([-0.9])
    assert entry["true"]["low"][0] == entry["true"]["high"][0] == 2.0  # the runs agree


def test_fitness_change_mean_per_run_then_over_runs():
    """Two body mutants in one generation of run 0 and one in run 1: run 0's mean counts once."""
    land = _landscape(T_HAND)
    pool0 = _afpo_pool(0, 0.2)
    pool0.loc[pool0.uid == 3, ["mutation", "body_id", "fitness"]] = ["body", B3, 0.1]  # T: -1 - 1, obs 0.1 - 0.5
    recs = _records(("afpo", pd.concat([pool0, _afpo_pool(1, 0.0)])))
    entry = cn.fitness_change_numbers(land, land.initial, recs, window=1, n_resamples=100)["algorithms"]["afpo"]
    run0 = np.mean([0.2 - 1.0, 0.1 - 0.5])
    assert entry["observed"]["mean"][0] == pytest.approx((run0 + -1.0) / 2)
    assert entry["true"]["mean"][0] == pytest.approx((np.mean([2.0, -2.0]) + 2.0) / 2)


def test_champions_hand_made_and_uphill_against_networkx(tmp_path):
    rng = np.random.default_rng(2)
    values = {int(i): float(v) for i, v in zip(IDS, rng.normal(size=len(IDS)))}
    land = _landscape(values)
    g = mg.morphology_graph("2x2")
    champs = pd.DataFrame({"algorithm": ["afpo"] * 3 + ["mip"] * 2, "source": [0, 0, 0, 1, 1],
                           "run": [0, 1, 2, 0, 1], "uid": [5] * 5, "body_id": IDS[[0, 10, 20, 30, 40]],
                           "fitness": [2.5, -1.0, 0.3, 3.0, 2.9]})
    n = cn.champions_numbers(land, land.initial, champs, g)
    top, bottom = max(values.values()), min(values.values())
    thr = bottom + 0.7 * (top - bottom)
    assert n["near_optimal_threshold"] == pytest.approx(thr)
    assert n["algorithms"]["afpo"]["n_reaching_near_optimal"] == sum(f >= thr for f in (2.5, -1.0, 0.3))
    brute = _brute_graph((2, 2))
    lm = {b for b in brute if all(values[m] <= values[b] for m in brute[b])}
    uphill = nx.DiGraph([(a, b) for a, b in brute.to_directed().edges if values[b] > values[a]])
    uphill.add_nodes_from(brute)
    for algorithm, bodies in (("afpo", IDS[[0, 10, 20]]), ("mip", IDS[[30, 40]])):
        want = [min(d for m, d in nx.single_source_shortest_path_length(uphill, int(b)).items() if m in lm)
                for b in bodies]
        assert n["algorithms"][algorithm]["uphill_steps_to_local_max"].tolist() == want
        assert n["algorithms"][algorithm]["n_local_maxima"] == sum(w == 0 for w in want)
    test, = n["mann_whitney"]                                 # 2 MIP runs: too few to compare
    assert (test["a"], test["b"], test["n_a"], test["n_b"]) == ("afpo", "mip", 3, 2)
    assert test["p_value"] is None and test["reason"] == "too few runs (n < 3 in a group)"


def test_morph_only_compares_with_every_cooptimizer():
    champs = pd.DataFrame({"algorithm": ["afpo"] * 3 + ["morph-only"] * 3, "source": [0] * 3 + [1] * 3,
                           "run": [0, 1, 2] * 2, "uid": [0] * 6, "body_id": [B1] * 6,
                           "fitness": [0.0, 0.1, 0.2, 1.0, 1.1, 1.2]})
    n = cn.morph_only_numbers(np.array([-5.0, 5.0]), champs)
    assert n["near_optimal_threshold"] == pytest.approx(2.0)
    assert n["morph_only_vs"] == {"afpo": pytest.approx(stats.mannwhitneyu([0, .1, .2], [1, 1.1, 1.2]).pvalue)}
    assert n["algorithms"]["morph-only"]["n_reaching_near_optimal"] == 0


def test_coop_vs_control_and_lineage():
    land = _landscape(T_HAND)
    T = land.initial.copy()
    coop = _afpo_pool()
    control = _pool([(0, k, k, -1, B2, "initial", v, 0, -1, True) for k, v in enumerate([2.0, 2.1])]
                    + [(1, 0, 2, 0, B2, "brain", 2.2, 1, -1, True), (1, 1, 1, -1, B2, "initial", 2.1, 1, -1, True)])
    c_fit = [2.2, 2.5, 2.0, 2.4, 2.1]
    ctrl_champs = pd.DataFrame({"run": range(5), "uid": [2] * 5, "body_id": [B2] * 5, "fitness": c_fit})
    recs = CooptRecords.from_frames([
        dict(algorithm="afpo", pool=coop, champions=champions_of(coop),
             body_best=pd.DataFrame({"run": [0, 0], "body_id": [B2, B1], "best_fitness": [2.9, 1.0]})),
        dict(algorithm="control-only", pool=pd.concat([control.assign(run=r) for r in range(5)]),
             champions=ctrl_champs, body_best=pd.DataFrame({"run": [0], "body_id": [B2], "best_fitness": [2.5]}))])
    n = cn.coop_vs_control_numbers(land, T, recs, n_top=2)
    first = n["bodies"][0]
    assert [b["body_id"] for b in n["bodies"]] == [B2, B1] and first["coop_best"] == 2.9
    scale = np.std(c_fit, ddof=1) * np.sqrt(1 + 1 / 5)          # Student-t predictive, df = 4
    assert first["p_control_reaches"] == pytest.approx(stats.t.sf((2.9 - np.mean(c_fit)) / scale, 4))
    assert first["predictive"]["df"] == 4 and first["control_reaching"]["n_reaching"] == 0
    assert n["bodies"][1]["n_control_runs"] == 0 and n["bodies"][1]["p_control_reaches"] is None
    assert n["bodies"][1]["reason"].startswith("no control-only records") and n["bodies_without_control_runs"] == [B1]
    found = cq.lineages(recs, [B2])
    line = found[B2]["coop"]
    assert line.uid.tolist() == [0, 2] and line.mutation.tolist() == ["initial", "body"]
    assert line.generation.tolist() == [0, 1] and found[B2]["coop_algorithm"] == "afpo"
    assert [c.uid.tolist() for c in found[B2]["control"]] == [[0, 2]] * 5


def test_lineage_reports_missing_ancestors():
    pool = _afpo_pool()
    pool = pool[pool.uid != 0]
    with pytest.raises(ValueError, match="individual 0 is not in the pool table"):
        rec.lineage(pool, 0, 2)


def test_landscape_update_numbers():
    land = _landscape(T_HAND)
    best = pd.DataFrame({"algorithm": ["mip"], "source": [0], "run": [0], "body_id": [B1], "best_fitness": [4.0]})
    n = cn.update_numbers(land, ls.compute_update(land, best))
    assert n["n_updated"] == 1 and n["n_updated_by_algorithm"] == {"mip": 1}
    assert n["updated_max"] == 4.0 and n["max_gain"] == pytest.approx(3.0)


def _long_lived_mutant_pool(survivor_label="body"):
    """Generation 1 makes body mutant uid2 (B1 -> B2, observed 1.5); it survives into generation
    2, whose own offspring are brain mutant uid4 and random uid5. ``survivor_label`` is the
    mutation written on uid2's generation-2 row: a survivor keeps its birth label, and no
    analysis may count it again as that generation's offspring."""
    return _pool([
        (0, 0, 0, -1, B1, "initial", 1.0, 0, -1, True),
        (0, 1, 1, -1, B1, "initial", 0.5, 0, -1, True),
        (1, 0, 0, -1, B1, "initial", 1.0, 1, -1, True),
        (1, 1, 1, -1, B1, "initial", 0.5, 1, -1, False),
        (1, 2, 2, 0, B2, "body", 1.5, 1, -1, True),
        (1, 3, 3, -1, B3, "random", -1.0, 0, -1, False),
        (2, 0, 0, -1, B1, "initial", 1.0, 2, -1, True),
        (2, 1, 2, 0, B2, survivor_label, 1.5, 2, -1, False),
        (2, 2, 4, 2, B2, "brain", 1.6, 2, -1, True),
        (2, 3, 5, -1, B3, "random", -1.0, 0, -1, False),
    ])


def test_newborn_marks_each_individuals_first_row():
    from analysis.inputs import newborn
    assert newborn(_long_lived_mutant_pool()).tolist() == [True, True, False, False, True, True,
                                                           False, False, True, True]


def test_survivors_are_not_counted_again_as_offspring():
    land = _landscape(T_HAND)
    recs = _records(("afpo", _long_lived_mutant_pool()))
    change = cn.fitness_change_numbers(land, land.initial, recs, window=1, n_resamples=100)["algorithms"]["afpo"]
    assert change["n_body_offspring"] == 1                     # uid2, once, in generation 1
    assert change["mean_observed"] == 0.5 and change["mean_true"] == 2.0
    assert np.isnan(change["observed"]["mean"][1])            # generation 2 made no body mutant
    counted = cn.counterfactual_numbers(land, land.initial, recs)["algorithms"]["afpo"]
    relabelled = cn.counterfactual_numbers(land, land.initial, _records(
        ("afpo", _long_lived_mutant_pool("initial"))))["algorithms"]["afpo"]
    assert np.isnan(counted["accuracy_body"][1])              # no body offspring in generation 2
    for key in ("accuracy", "accuracy_body", "recall"):
        np.testing.assert_array_equal(counted[key], relabelled[key])


def _champion_records(groups: dict) -> CooptRecords:
    """Records holding only champions: {algorithm: [(body, fitness), ...]}."""
    return CooptRecords.from_frames([
        dict(algorithm=a, pool=_pool([]), champions=pd.DataFrame(
            {"run": range(len(rows)), "uid": [0] * len(rows), "body_id": [b for b, _ in rows],
             "fitness": [f for _, f in rows]})) for a, rows in groups.items()])


def test_morph_only_names_a_constant_group_and_floors_p(tmp_path):
    """Every morph-only run on one body: the JSON says the group is constant and which test was
    run; the sentence says so and prints p < 1e-6, not the asymptotics' 1e-27."""
    land = _landscape(T_HAND)
    rng = np.random.default_rng(0)
    recs = _champion_records({"afpo": [(B1, f) for f in rng.normal(-1, 0.3, 20)],
                              "morph-only": [(B2, 3.0)] * 30})
    result = cs.morph_only(land, land.initial, recs, tmp_path)
    mo = result.numbers["algorithms"]["morph-only"]
    assert mo["all_same_fitness"] and mo["n_distinct_fitness"] == 1 and mo["n_distinct_bodies"] == 1
    test, = result.numbers["mann_whitney"]
    assert test["constant"] == ["morph-only"] and test["method"] == "exact" and test["p_value"] < 1e-6
    assert f"Every morphology-only run ended on the same body (id {B2}, fitness 3.00)" in result.summary
    assert "p < 1e-6" in result.summary and "20 of 20 AFPO champions below morphology-only's single value and 0 above" in result.summary
    assert "p < 1e-6" in result.summary and "e-0" not in result.summary and "e-1" not in result.summary


def test_champion_tests_name_the_minimum(tmp_path):
    recs = _champion_records({"afpo": [(B1, 0.1), (B1, 0.2), (B1, 0.3)], "morph-only": [(B2, 3.0)]})
    land = _landscape(T_HAND)
    result = cs.morph_only(land, land.initial, recs, tmp_path)
    assert result.numbers["morph_only_vs"] == {"afpo": None}
    assert "not tested: too few runs (n < 3 in a group)" in result.summary


def test_coop_vs_control_without_control_runs_says_which_are_needed(tmp_path):
    land = _landscape(T_HAND)
    recs = _records(("afpo", _afpo_pool()))
    n = cn.coop_vs_control_numbers(land, land.initial, recs, n_top=2)
    assert n["n_with_control_runs"] == 0 and n["bodies_without_control_runs"] == [B2, B1]
    text = ct.coop_vs_control_text(n)
    assert "0 bodies have them" not in text and "no control-only records" in text
    assert f"bodies {B2}, {B1}" in text and "at least 5 each" in text and "cli.py coopt control-only" in text


def test_coop_vs_control_text_prints_probabilities_with_sensible_precision():
    body = {"rank": 1, "body_id": 7, "n_control_runs": 5, "p_control_reaches": 0.99999999999928,
            "control_reaching": {"n_reaching": 5}, "reason": None}
    few = {"rank": 2, "body_id": 8, "n_control_runs": 3, "p_control_reaches": None,
           "control_reaching": {"n_reaching": 1}, "reason": "too few runs (n < 5)"}
    text = ct.coop_vs_control_text({"n_top": 2, "bodies": [body, few], "n_p_below_0_01": 0})
    assert "#1 (id 7) P > 0.999 (5 of 5 runs reach it)" in text and "0.99999" not in text
    assert "#2 (id 8): too few runs (n < 5) (3 runs)" in text
    alone = ct.coop_vs_control_text({"n_top": 1, "bodies": [few], "n_p_below_0_01": 0})
    assert "0 of 0" not in alone and "No probability for #2 (id 8)" in alone
