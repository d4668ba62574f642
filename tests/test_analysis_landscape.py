"""Landscape loading, the landscape update (T), and the co-optimization records adapter."""

import json

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from analysis import inputs, landscape as ls
from evo.landscape import records
from fake_coopt import write_fake_landscape, write_frames


@pytest.fixture()
def land_dir(tmp_path):
    return write_fake_landscape(tmp_path / "land", "2x2", generations=5, seed=1)


def _body_best(rows):
    return pd.DataFrame(rows, columns=["algorithm", "source", "run", "body_id", "best_fitness"])


def test_load_reads_scalars_and_trajectories_on_demand(land_dir):
    land = ls.load(land_dir)
    frame = records.load_landscape(land_dir)
    assert land.grid == "2x2" and len(land) == 112 and not land.is_updated
    assert np.array_equal(land.initial, frame.best_fitness) and land.trajectories is None
    assert land.load_trajectories().shape == (112, 5)
    with pytest.raises(ValueError, match="lacks 1 bodies"):
        land.index_of([land.ids[0], 0])


def test_update_takes_the_best_coopt_observation(land_dir):
    land = ls.load(land_dir)
    a, b, c = land.ids[:3]
    best = _body_best([("afpo", 0, 0, a, land.initial[0] + 1.0),      # raises a
                       ("mip", 1, 3, a, land.initial[0] + 2.0),       # raises a more
                       ("map-elites", 2, 1, b, land.initial[1] - 1.0),  # lower: no change
                       ("control-only", 3, 0, c, 99.0),                 # treatments never update
                       ("morph-only", 4, 0, c, 99.0)])
    up = ls.compute_update(land, best)
    assert up.fitness[0] == land.initial[0] + 2.0 and up.algorithm[0] == "mip" and up.run[0] == 3
    assert up.source[0] == 1 and up.raised.tolist()[:3] == [True, False, False]
    assert np.array_equal(up.fitness[1:], land.initial[1:])
    assert up.counts() == {"n_updated": 1, "n_updated_by_algorithm": {"mip": 1}}
    with pytest.raises(ValueError, match="lacks"):
        ls.compute_update(land, _body_best([("afpo", 0, 0, 0, 1.0)]))


def test_updated_landscape_round_trip(land_dir, tmp_path):
    land = ls.load(land_dir)
    best = _body_best([("afpo", 0, 2, land.ids[5], 10.0), ("map-elites", 1, 0, land.ids[7], 11.0)])
    up = ls.compute_update(land, best)
    manifest = ls.write_updated_landscape(land, up, tmp_path / "upd", ["runs/a", "runs/b"])
    assert manifest["updated"] and manifest["n_updated"] == 2
    again = ls.load(tmp_path / "upd")
    assert again.is_updated and np.array_equal(again.updated, up.fitness)
    assert np.array_equal(again.initial, land.initial)
    assert np.array_equal(again.load_trajectories(), land.load_trajectories())
    stored = ls.true_fitness(again, None)
    assert stored.counts() == up.counts()
    assert records.read_manifest(tmp_path / "upd")["source"]["runs"] == ["runs/a", "runs/b"]
    with pytest.raises(records.LandscapeFileError, match="already an updated"):
        ls.write_updated_landscape(again, up, tmp_path / "upd2")
    with pytest.raises(records.LandscapeFileError, match="not empty"):
        ls.write_updated_landscape(land, up, tmp_path / "upd")


def test_imported_updated_values_count_as_updated(land_dir):
    frame = records.load_landscape(land_dir)
    frame[records.UPDATED] = frame.best_fitness + np.where(np.arange(len(frame)) < 4, 1.0, 0.0)
    land = ls.Landscape.from_frame(frame)
    up = ls.true_fitness(land, _body_best([("afpo", 0, 0, land.ids[9], 50.0)]))  # runs ignored
    assert up.counts() == {"n_updated": 4, "n_updated_by_algorithm": {"unknown": 4}}
    assert up.fitness[9] == land.initial[9]


def _pool_rows():
    return pd.DataFrame({"run": [0, 0], "generation": [0, 0], "slot": [1, 0], "uid": [1, 0],
                         "parent_uid": [-1, -1], "body_id": [93, 94], "mutation": ["initial"] * 2,
                         "fitness": [1.0, 2.0], "age": [0, 0], "cell": [-1, -1], "selected": [True, True]})


def test_records_adapter_reads_the_provisional_layout(tmp_path):
    write_frames(tmp_path / "a", "afpo", _pool_rows().assign(algorithm="afpo"), "2x2", pop=2)
    recs = inputs.read_runs([tmp_path / "a"])
    assert recs.algorithms == ["afpo"] and recs.grids == {"2x2"}
    (source, pool), = list(recs.pools())
    assert pool.slot.tolist() == [0, 1] and pool.dtypes["uid"] == np.int64
    champs = recs.champions()
    assert champs.columns.tolist() == ["algorithm", "source", "run", "uid", "body_id", "fitness"]
    assert champs.fitness.tolist() == [2.0]
    assert set(recs.body_best().body_id) == {93, 94}


def test_records_adapter_errors(tmp_path):
    with pytest.raises(inputs.RecordsError, match="no such records directory"):
        inputs.read_runs([tmp_path / "missing"])
    (tmp_path / "x").mkdir()
    with pytest.raises(inputs.RecordsError, match="no manifest.json"):
        inputs.read_runs([tmp_path / "x"])
    (tmp_path / "x" / "manifest.json").write_text(json.dumps({"kind": "sweep"}))
    with pytest.raises(inputs.RecordsError, match="not a voxtaichi-coopt manifest"):
        inputs.read_runs([tmp_path / "x"])
    bad = _pool_rows().drop(columns="age")
    recs = inputs.CooptRecords.from_frames([{"algorithm": "mip", "pool": bad}])
    with pytest.raises(inputs.RecordsError, match=r"no column\(s\) \['age'\]"):
        next(recs.pools())
    twice = pd.concat([_pool_rows(), _pool_rows()])
    with pytest.raises(inputs.RecordsError, match="occurs twice"):
        next(inputs.CooptRecords.from_frames([{"algorithm": "mip", "pool": twice}]).pools())
    odd = _pool_rows().assign(mutation=["initial", "crossover"])
    with pytest.raises(inputs.RecordsError, match="unknown mutation"):
        next(inputs.CooptRecords.from_frames([{"algorithm": "mip", "pool": odd}]).pools())
    with pytest.raises(inputs.RecordsError, match="unknown algorithm"):
        inputs.CooptRecords.from_frames([{"algorithm": "nsga", "pool": _pool_rows()}])


def _with_fitness(source, out, fitness):
    """A copy of landscape `source` with best_fitness replaced."""
    table = records.read_landscape_table(source)
    table = table.set_column(table.schema.get_field_index("best_fitness"), "best_fitness",
                             pa.array(np.asarray(fitness, np.float64)))
    out.mkdir()
    records.write_manifest(out, records.read_manifest(source))
    records.write_table_atomic(table, out / records.chunk_name(0, len(fitness)))
    return out


def _drawn_figures(monkeypatch) -> list:
    """Every matplotlib Figure the analyses save from now on, in order (before it is written)."""
    from analysis import figures
    drawn, save = [], figures.save

    def recording_save(fig, path):
        drawn.append(fig)
        return save(fig, path)
    monkeypatch.setattr(figures, "save", recording_save)
    return drawn


def _check_comparison_figure(fig, a, b, n, labels):
    """The scatter of b against a and the histogram of the gains, against the inputs and the JSON."""
    import matplotlib.collections as mcoll
    left, right = fig.axes
    dots = {c.get_label(): np.asarray(c.get_offsets(), float) for c in left.collections
            if isinstance(c, mcoll.PathCollection)}
    top = dots.pop(f"top {n['top_fraction']:.0%} of either")
    every = np.vstack([dots.pop("bodies"), top])
    assert not dots and len(every) == n["n_bodies"] == len(a)
    drawn_pairs = every[np.lexsort((every[:, 1], every[:, 0]))]
    pairs = np.c_[a, b][np.lexsort((b, a))]
    np.testing.assert_array_equal(drawn_pairs, pairs)                # one dot (a, b) per body
    assert len(top) == n["spearman_top_union"]["n"]
    assert left.get_xlabel().startswith(f"{labels[0]}: ") and left.get_ylabel() == labels[1]
    assert f"Spearman {n['spearman_all']['rho']:.3f} (all)" in left.get_title()
    counts, edges = np.histogram(b - a, bins=40)
    np.testing.assert_allclose([p.get_height() for p in right.patches], counts)
    np.testing.assert_allclose([p.get_x() for p in right.patches], edges[:-1])
    vertical = sorted(line.get_xdata()[0] for line in right.lines)
    np.testing.assert_allclose(vertical, sorted([0.0, n["median_gain"]]))
    assert right.get_title() == f"{n['share_improved']:.0%} of {n['n_bodies']} bodies improved"


def test_compare_landscapes_measures_gain_and_rank_agreement(land_dir, tmp_path, monkeypatch):
    from analysis.landscape_compare import compare_landscapes
    drawn = _drawn_figures(monkeypatch)
    a = records.load_landscape(land_dir, columns=["morphology_id", "best_fitness"])["best_fitness"].to_numpy()
    gain = np.where(np.arange(len(a)) % 4 == 0, -0.1, 0.3)  # 3 of 4 bodies improve by 0.3
    b_dir = _with_fitness(land_dir, tmp_path / "b", a + gain)
    result = compare_landscapes(land_dir, b_dir, tmp_path / "out", labels=("A", "B"))
    n = result.numbers
    assert n["n_bodies"] == len(a) and n["median_gain"] == pytest.approx(0.3)
    assert n["share_improved"] == pytest.approx(np.mean(gain > 0)) and n["share_worse"] == pytest.approx(0.25)
    assert -1 <= n["spearman_all"]["rho"] < 1 and n["spearman_top_union"]["n"] >= n["n_top"]
    monotone = compare_landscapes(land_dir, _with_fitness(land_dir, tmp_path / "c", 2 * a + 1), tmp_path / "out")
    assert monotone.numbers["spearman_all"]["rho"] == pytest.approx(1.0)
    assert monotone.numbers["spearman_top_by_a"]["rho"] == pytest.approx(1.0)
    assert (tmp_path / "out" / "compare.json").exists() and result.figures[0].exists()
    assert len(drawn) == 2                                     # one figure per comparison
    written = json.loads((tmp_path / "out" / "compare.json").read_text())  # the second's numbers
    _check_comparison_figure(drawn[0], a, a + gain, n, ("A", "B"))
    _check_comparison_figure(drawn[1], a, 2 * a + 1, written, ("land", "c"))
    other = write_fake_landscape(tmp_path / "other", "2x3", generations=3)
    with pytest.raises(ValueError, match="hold different bodies"):
        compare_landscapes(land_dir, other, tmp_path / "out")


def test_compare_on_common_bodies_takes_each_bodys_own_values(land_dir, tmp_path):
    from analysis.landscape_compare import compare_landscapes
    table = records.read_landscape_table(land_dir)
    a = table["best_fitness"].to_numpy()
    rows = np.arange(1, len(a), 3)                          # a replicate of every third body
    part = table.take(rows)
    part = part.set_column(part.schema.get_field_index("best_fitness"), "best_fitness",
                           pa.array(a[rows] + np.arange(len(rows)) % 2))   # +1 on every other
    b_dir = tmp_path / "part"
    b_dir.mkdir()
    records.write_manifest(b_dir, records.read_manifest(land_dir))
    records.write_table_atomic(part, b_dir / records.chunk_name(0, len(rows)))
    with pytest.raises(ValueError, match="or pass --common"):
        compare_landscapes(land_dir, b_dir, tmp_path / "out")
    n = compare_landscapes(land_dir, b_dir, tmp_path / "out", common=True).numbers
    assert n["bodies"] == "common" and n["n_bodies"] == len(rows)
    assert n["share_improved"] == pytest.approx(np.mean(np.arange(len(rows)) % 2 == 1))
    assert n["max_gain"] == pytest.approx(1.0) and n["min_gain"] == 0.0
    assert n["spearman_top_by_a"]["n"] < 5 and n["spearman_top_by_a"]["rho"] is None  # too few


def _screen_csv(path, rows):
    pd.DataFrame(rows, columns=["task", "morphology_id", "fitness"]).to_csv(path, index=False)
    return path


def test_compare_reads_a_gait_screen_of_the_landscapes_task(land_dir, tmp_path):
    """A gait screen against a trained landscape: the screen's rows of the landscape's task
    (Walker-v0 for records from before tasks were recorded), in its grid."""
    from analysis.landscape_compare import compare_landscapes
    frame = records.load_landscape(land_dir, columns=["morphology_id", "best_fitness"])
    ids, trained = frame.morphology_id.to_numpy(), frame.best_fitness.to_numpy()
    gait = trained - np.where(np.arange(len(ids)) % 2 == 0, 0.5, -0.25)   # half the bodies better
    screen = _screen_csv(tmp_path / "screen.csv",
                         [("Walker-v0", i, g) for i, g in zip(ids, gait)]
                         + [("Jumper-v0", i, 0.0) for i in ids])            # another task's rows
    n = compare_landscapes(screen, land_dir, tmp_path / "out", labels=("gaits", "trained")).numbers
    assert n["n_bodies"] == len(ids) and n["share_improved"] == pytest.approx(0.5)
    assert n["max_gain"] == pytest.approx(0.5) and n["min_gain"] == pytest.approx(-0.25)
    assert n["a"]["best"] == pytest.approx(gait.max()) and n["b"]["best"] == pytest.approx(trained.max())
    flipped = compare_landscapes(land_dir, screen, tmp_path / "out").numbers   # either side
    assert flipped["median_gain"] == pytest.approx(-n["median_gain"])
    part = _screen_csv(tmp_path / "part.csv", [("Walker-v0", i, 1e-3 * i) for i in ids[::2]])
    with pytest.raises(ValueError, match="or pass --common"):
        compare_landscapes(part, land_dir, tmp_path / "out")
    assert compare_landscapes(part, land_dir, tmp_path / "out", common=True).numbers["n_bodies"] == len(ids[::2])


def test_compare_of_t_reads_the_updated_fitness(land_dir, tmp_path):
    from analysis.landscape_compare import compare_landscapes
    land = ls.load(land_dir)
    raised = land.initial + np.where(np.arange(len(land)) % 3 == 0, 1.0, 0.0)   # T: a third raised
    updated = tmp_path / "updated"
    ls.write_updated_landscape(land, ls.Update(raised, np.full(len(land), "initial", object),
                                               np.full(len(land), -1), np.full(len(land), -1),
                                               raised > land.initial), updated)
    screen = _screen_csv(tmp_path / "screen.csv", [("Walker-v0", i, f) for i, f in zip(land.ids, land.initial)])
    swept = compare_landscapes(screen, updated, tmp_path / "out").numbers
    assert swept["fitness"] == ["screen fitness", "best_fitness"] and swept["max_gain"] == 0.0
    t = compare_landscapes(screen, updated, tmp_path / "out", updated=True).numbers
    assert t["fitness"] == ["screen fitness", "updated_fitness"] and t["share_improved"] == pytest.approx(np.mean(raised > land.initial))
    with pytest.raises(ValueError, match="no updated fitness"):
        compare_landscapes(screen, land_dir, tmp_path / "out", updated=True)


@pytest.mark.parametrize("rows, columns, message", [
    ([("Jumper-v0", 93, 0.0)], None, r"no screened body of Walker-v0 \(it holds \['Jumper-v0'\]\)"),
    ([("Walker-v0", 93, 0.0)], ["morphology_id", "fitness"], r"lacks \['task'\]"),
    ([("Walker-v0", 93, 0.0), ("Walker-v0", 93, 1.0)], None, "screens some bodies twice"),
    ([("Walker-v0", 0, 0.0)], None, "not viable 2x2 bodies, e.g. \\[0\\]"),
    ([("Walker-v0", 93, "abc")], None, "fitness holds values that are not numbers, e.g. 'abc'"),
    ([("Walker-v0", "x93", 1.0)], None, "morphology_id holds values that are not numbers"),
])
def test_a_gait_screen_that_does_not_fit_is_refused_by_name(land_dir, tmp_path, rows, columns, message):
    from analysis.landscape_compare import compare_landscapes
    path = _screen_csv(tmp_path / "s.csv", rows)
    if columns:
        pd.read_csv(path)[columns].to_csv(path, index=False)
    with pytest.raises(ValueError, match=message):
        compare_landscapes(path, land_dir, tmp_path / "out")
    with pytest.raises(ValueError, match="both files"):
        compare_landscapes(path, path, tmp_path / "out")


def test_compare_with_robust_reads_the_screens_median_under_perturbations(land_dir, tmp_path):
    from analysis.landscape_compare import compare_landscapes
    land = ls.load(land_dir)
    spread = 0.1 * (np.arange(len(land)) % 3)
    screened = pd.DataFrame({"task": "Walker-v0", "morphology_id": land.ids, "fitness": land.initial + 1.0 + spread,
                             "robust_fitness": land.initial - 1.0 - spread})   # lucky draws: medians lower
    screen = tmp_path / "robust.csv"
    screened.to_csv(screen, index=False)
    plain = compare_landscapes(screen, land_dir, tmp_path / "out").numbers
    robust = compare_landscapes(screen, land_dir, tmp_path / "out", robust=True).numbers
    assert plain["median_gain"] == pytest.approx(-1.1) and robust["median_gain"] == pytest.approx(1.1)
    assert robust["fitness"] == ["screen robust_fitness", "best_fitness"]
    screened.drop(columns="robust_fitness").to_csv(screen, index=False)
    with pytest.raises(ValueError, match="no robust_fitness column"):
        compare_landscapes(screen, land_dir, tmp_path / "out", robust=True)
    with pytest.raises(ValueError, match="neither side is a screen"):
        compare_landscapes(land_dir, land_dir, tmp_path / "out", robust=True)
