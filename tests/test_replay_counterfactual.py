"""analysis/independent_replay.py (an independent counterfactual replay) against
analysis.coopt_numbers.counterfactual_numbers on the same in-memory records."""

import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from analysis import coopt_numbers as cn, independent_replay as rc, landscape as ls
from analysis.inputs import CooptRecords
from fake_coopt import body_best_of, champions_of, fake_run, write_fake_landscape, write_fake_records
from voxtaichi.morphology import enumerate_viable, neighbours_of

IDS = enumerate_viable("2x2")
B1 = int(IDS[0])
B2 = int(neighbours_of(B1, "2x2")[0])
B3 = int(next(i for i in IDS if i not in neighbours_of(B1, "2x2") and i != B1))
COLUMNS = ["generation", "slot", "uid", "parent_uid", "body_id", "mutation", "fitness", "age", "cell", "selected"]


def _landscape(values: dict, default=-4.0) -> ls.Landscape:
    f = np.array([values.get(int(i), default) for i in IDS], float)
    return ls.Landscape(IDS.copy(), "2x2", f, np.zeros(len(IDS), np.int64), np.zeros(len(IDS), np.int64))


def _lived_pool(run: int, mutant_body: int) -> pd.DataFrame:
    """AFPO, population 2: body mutant uid2 (made in generation 1) survives generation 2 and is
    dropped in generation 3, keeping its ``body`` label; each generation also makes two
    offspring and one random individual. Flags follow coopt_select on the recorded fitness."""
    rows = [
        (0, 0, 0, -1, B1, "initial", 1.0, 0, -1, True),
        (0, 1, 1, -1, B1, "initial", 0.5, 0, -1, True),
        (1, 0, 0, -1, B1, "initial", 1.0, 1, -1, False),
        (1, 1, 1, -1, B1, "initial", 0.5, 1, -1, False),
        (1, 2, 2, 0, mutant_body, "body", 1.5, 1, -1, True),
        (1, 3, 3, 1, B1, "brain", 0.6, 1, -1, False),
        (1, 4, 4, -1, B3, "random", -1.0, 0, -1, True),
        (2, 0, 2, 0, mutant_body, "body", 1.5, 2, -1, True),
        (2, 1, 4, -1, B3, "random", -1.0, 1, -1, False),
        (2, 2, 5, 2, mutant_body, "brain", 1.4, 2, -1, False),
        (2, 3, 6, 4, B1, "body", -0.5, 1, -1, True),
        (2, 4, 7, -1, B3, "random", -2.0, 0, -1, False),
        (3, 0, 2, 0, mutant_body, "body", 1.5, 3, -1, False),
        (3, 1, 6, 4, B1, "body", -0.5, 2, -1, False),
        (3, 2, 8, 2, mutant_body, "brain", 1.6, 3, -1, True),
        (3, 3, 9, 6, B1, "brain", -0.4, 2, -1, True),
        (3, 4, 10, -1, B3, "random", -1.5, 0, -1, False),
    ]
    frame = pd.DataFrame(rows, columns=COLUMNS)
    frame.insert(0, "run", run)
    return frame


def _project(land, sets):
    recs = CooptRecords.from_frames([dict(algorithm=a, pool=p, champions=champions_of(p),
                                          body_best=body_best_of(p)) for a, p in sets])
    return cn.counterfactual_numbers(land, land.initial, recs)["algorithms"]


def _mine(land, sets):
    pools: dict[str, list] = {}
    for a, p in sets:
        pools.setdefault(a, []).append(p)
    return rc.replay(pools, dict(zip(IDS.tolist(), land.initial.tolist())))


def _assert_same(mine, theirs):
    assert sorted(mine) == sorted(theirs)
    for a, entry in mine.items():
        assert entry["n_runs"] == theirs[a]["n_runs"]
        assert entry["replay_check"] == theirs[a]["replay_check"]
        for key in (*rc.KEYS, *(f"mean_{k}" for k in rc.KEYS)):
            assert rc.max_difference(entry[key], theirs[a][key]) <= rc.TOLERANCE, (a, key)


def test_long_lived_body_mutant_is_scored_once():
    land = _landscape({B1: 1.0, B2: 3.0, B3: -1.0})
    mine = _mine(land, [("afpo", _lived_pool(0, B2))])["afpo"]
    # g1: uid2 kept / uid3 dropped both ways; g2: uid5, uid6 both mismatch; g3: only brain mutants
    assert mine["accuracy"] == [1.0, 0.0, 0.5] and mine["recall"] == [1.0, 0.0, 1.0]
    assert mine["accuracy_body"][:2] == [1.0, 0.0] and math.isnan(mine["accuracy_body"][2])
    assert mine["replay_check"] == {"generations": 3, "reproduced": 3}
    sets = [("afpo", _lived_pool(0, B2)), ("afpo", _lived_pool(1, B3)),
            ("mip", pd.concat([_lived_pool(0, B2), _lived_pool(1, B3)], ignore_index=True))]
    _assert_same(_mine(land, sets), _project(land, sets))


def test_simulated_records_agree_with_the_analysis():
    land = _landscape({int(i): float(v) for i, v in zip(IDS, np.random.default_rng(2).normal(size=len(IDS)))})
    sets = [(a, pd.concat([pd.DataFrame(fake_run(a, IDS, land.initial, "2x2", 25, 5, seed=7 + r)).assign(run=r)
                           for r in range(2)], ignore_index=True)) for a in ("afpo", "mip", "map-elites")]
    mine = _mine(land, sets)
    _assert_same(mine, _project(land, sets))
    # 2 runs of generations 0..24: the selections of 1..24 replay
    assert all(e["replay_check"] == {"generations": 48, "reproduced": 48} for e in mine.values())


def test_max_difference_reads_json_nulls():
    assert rc.max_difference([1.0, math.nan], [1.0, None]) == 0.0
    assert rc.max_difference([1.0, math.nan], [1.0, 0.5]) == math.inf
    assert rc.max_difference([1.0], [1.0, 2.0]) == math.inf
    assert rc.max_difference(math.nan, None) == 0.0


def test_chosen_records_replay_and_a_flipped_fate_is_caught(tmp_path, capsys):
    land_dir = write_fake_landscape(tmp_path / "landscape")
    land = pq.read_table(next(land_dir.glob("part-*.parquet"))).to_pandas()
    runs = write_fake_records(tmp_path / "afpo", "afpo", land.morphology_id.to_numpy(),
                              land.best_fitness.to_numpy(), "2x2", generations=6, runs=2)
    assert rc.main(["--landscape", str(land_dir), "--runs", str(runs)]) == 0
    assert "AGREE" in capsys.readouterr().out
    import cli                                   # the same check as `analyze replay-check`
    assert cli.main(["analyze", "replay-check", "--landscape", str(land_dir), "--runs", str(runs)]) == 0
    assert "AGREE" in capsys.readouterr().out
    chunk = sorted(runs.glob("pool-*.parquet"))[-1]
    pool = pq.read_table(chunk).to_pandas()
    row = pool.index[pool.generation == pool.generation.max()][0]
    pool.loc[row, "selected"] = not pool.loc[row, "selected"]
    pq.write_table(pa.Table.from_pandas(pool, preserve_index=False), chunk)
    assert rc.main(["--landscape", str(land_dir), "--runs", str(runs)]) == 1
    assert "records do not replay" in capsys.readouterr().out
    assert cli.main(["analyze", "replay-check", "--landscape", str(land_dir), "--runs", str(runs)]) == 1
    with pytest.raises(SystemExit):
        rc.main(["--runs", str(runs)])


def test_the_independent_replay_imports_nothing_of_the_project():
    """It checks the analysis only while it shares none of its code."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(rc.__file__).read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module and node.level == 0}
    assert imported and not imported & {"analysis", "evo", "voxtaichi", "commands", "benchmarks"}, imported
    assert not any(isinstance(node, ast.ImportFrom) and node.level for node in ast.walk(tree))
