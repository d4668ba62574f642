"""evo.coopt.learning: the inner loop is the stand-alone trainer, both inheritance modes, the
episode accounting, the budget, resume after a kill, and records that still replay."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from analysis.coopt_queries import replay_pool
from evo import store
from evo.coopt import driver
from evo.coopt import records as rec
from evo.coopt.algorithms import CooptConfig, CooptConfigError
from evo.coopt.driver import run_coopt
from evo.coopt.fitness import fitness_source
from evo.coopt.learning import Learning, LearningConfigError, learn
from evo.mlp import init_weights
from evo.population import MUTATIONS
from evo.trainers.afpo import AFPOConfig
from evo.trainers.es import ESConfig
from voxtaichi.portable import torch_capability
from test_sweep import toy_evaluate
from voxtaichi.morphology import bodies_from_ids, enumerate_viable

ROOT = Path(__file__).resolve().parents[1]
TESTS_DIR = Path(__file__).resolve().parent
GRID = "2x2"
LEARNING = dict(grid=GRID, n_runs=3, generations=7, pop_size=6, checkpoint_every=3)


def config(inheritance="lamarckian", **overrides):
    learning = Learning("es", 2, inheritance=inheritance, pop_size=4)
    return CooptConfig("afpo", **{**LEARNING, "learning": learning, **overrides})


class Counting:
    """toy_evaluate, counting the episodes it answers."""

    version = 1

    def __init__(self):
        self.episodes = 0

    def __call__(self, bodies, weights, precision="f64", arch="cpu"):
        self.episodes += len(weights)
        return toy_evaluate(bodies, weights, precision, arch)


def batch_evaluate(body_ids, weights):
    out = toy_evaluate(bodies_from_ids(body_ids, GRID), weights)
    return out["fitness"], out["env_steps"]


def run(cfg, out, evaluate=toy_evaluate, **kwargs):
    return run_coopt(cfg, out, evaluate=evaluate, episodes_per_s=1e4, progress=False,
                     log=lambda _: None, **kwargs)


def tables(out):
    return {p.name: pq.read_table(p) for p in sorted(Path(out).glob("*.parquet"))}


@pytest.mark.parametrize("method, trainer_config, per_learner", [
    ("es", ESConfig(pop_size=6, generations=3), 6 + 2 * 7),
    ("afpo", AFPOConfig(pop_size=6, generations=3), 6 + 2 * 7)])
def test_a_k_step_inner_loop_is_k_generations_of_the_stand_alone_trainer(method, trainer_config, per_learner):
    rng = np.random.default_rng(1)
    ids = enumerate_viable(GRID)[[3, 50, 50, 90]]
    weights = init_weights(rng, len(ids), GRID)
    own = batch_evaluate(ids, weights)[0]
    keys = np.array([[0, 4], [0, 9], [1, 9], [2, 30]])
    learning = Learning(method, 3, pop_size=6)
    learned = learn(learning, GRID, 7, keys, ids, weights, own, batch_evaluate)

    trainer = trainer_config.make(GRID)
    state = trainer.init(ids, 7, centers=weights, keys=keys)
    for _ in range(3):
        cands, state = trainer.ask(state)
        f, _ = batch_evaluate(cands.body_id.reshape(-1), cands.weights.reshape(-1, weights.shape[1]))
        state, _ = trainer.tell(state, cands, f.reshape(cands.shape))
    assert trainer.done(state)
    best, best_weights = trainer.best(state)
    improved = best > own
    assert improved.any()
    np.testing.assert_array_equal(learned.fitness, np.where(improved, best, own))
    np.testing.assert_array_equal(learned.weights, np.where(improved[:, None], best_weights, weights))
    assert (learned.fitness >= own).all()                       # learning never lowers fitness
    assert learning.episodes_per_learner == per_learner
    assert learning.episodes(np.array([MUTATIONS.index(m) for m in ("body", "brain", "random", "initial")])
                             ).tolist() == [1 + per_learner, 1, 1 + per_learner, 1 + per_learner]
    # each learner depends on nothing else in the batch: alone it learns the same
    for m in range(len(ids)):
        alone = learn(learning, GRID, 7, keys[m:m + 1], ids[m:m + 1], weights[m:m + 1], own[m:m + 1],
                      batch_evaluate)
        assert alone.fitness[0] == learned.fitness[m]
        np.testing.assert_array_equal(alone.weights[0], learned.weights[m])
    # two learners on one body, with other keys, search differently
    assert not np.array_equal(learned.weights[1], learned.weights[2]) or best[1] <= own[1]


def test_the_sweeps_trainers_start_as_they_did_without_centers():
    ids = enumerate_viable(GRID)[[3, 50]]
    for config in (ESConfig(pop_size=4, generations=2), AFPOConfig(pop_size=4, generations=2)):
        trainer = config.make(GRID)
        plain, _ = trainer.ask(trainer.init(ids, 5))
        keyed, _ = trainer.ask(trainer.init(ids, 5, keys=ids[:, None]))   # morphology_rng(seed, id) is keyed_rng(seed, id)
        np.testing.assert_array_equal(plain.weights, keyed.weights)
        state = trainer.init(ids, 5)
        assert "start" not in state.to_arrays()                        # sweep checkpoints unchanged


def _survivors(out) -> tuple[np.ndarray, np.ndarray]:
    """(uid, weights) of run 0's population in its checkpoint, by uid."""
    with np.load(Path(out) / rec.CHECKPOINT) as data:
        uid, weights = data["run0.population.uid"], data["run0.population.weights"]
    order = np.argsort(uid)
    return uid[order], weights[order]


def _initial_controllers(uids) -> np.ndarray:
    """The controllers the initial population was asked with (learning does not change the ask)."""
    from evo.coopt.algorithms import make_optimizer

    opt = make_optimizer(CooptConfig("afpo", **{**LEARNING, "n_runs": 1}))
    cands, _ = opt.ask(opt.init(0))
    by_uid = dict(zip(cands.individuals.uid.tolist(), cands.individuals.weights))
    return np.array([by_uid[int(u)] for u in uids])


def test_lamarckian_inherits_the_learned_controller_baldwinian_the_genome(tmp_path):
    common = dict(generations=1, n_runs=1)
    dirs = {name: tmp_path / name for name in ("plain", "lamarckian", "baldwinian")}
    run(CooptConfig("afpo", **{**LEARNING, **common}), dirs["plain"])
    for mode in ("lamarckian", "baldwinian"):
        run(config(mode, **common), dirs[mode])
    pools = {name: rec.load_pool(d) for name, d in dirs.items()}
    for mode in ("lamarckian", "baldwinian"):  # the same individuals, judged after the same learning
        np.testing.assert_array_equal(pools[mode]["uid"], pools["plain"]["uid"])
        np.testing.assert_array_equal(pools[mode]["fitness_before_learning"], pools["plain"]["fitness"])
    np.testing.assert_array_equal(pools["lamarckian"]["fitness"], pools["baldwinian"]["fitness"])
    uid, weights = _survivors(dirs["baldwinian"])
    np.testing.assert_array_equal(weights, _initial_controllers(uid))        # the genome, unlearned
    uid, weights = _survivors(dirs["lamarckian"])
    row = pools["lamarckian"].set_index("uid").loc[uid]
    improved = (row["fitness"] > row["fitness_before_learning"]).to_numpy()
    assert improved.any()
    changed = ~np.all(weights == _initial_controllers(uid), axis=1)
    np.testing.assert_array_equal(changed, improved)                         # the learned controller


def test_episodes_are_accounted_and_the_budget_stops_each_run(tmp_path):
    counting = Counting()
    budget = 240
    summary = run(config(budget_episodes=budget, generations=50), tmp_path / "r", evaluate=counting)
    pool = rec.load_pool(tmp_path / "r")
    manifest = rec.read_coopt_manifest(tmp_path / "r")
    per_run = pool.groupby("run")["episodes"].sum()
    assert per_run.tolist() == manifest["run_episodes"]
    assert summary.episodes == counting.episodes == per_run.sum()
    assert (per_run <= budget).all() and (per_run > budget - 60).all()   # a generation costs < 60 here
    assert max(manifest["run_generations"]) == manifest["generations_run"] == summary.n_generations_run < 50
    learner = pool["episodes"] > 1
    assert (pool.loc[learner, "episodes"] == 1 + config().learning.episodes_per_learner).all()
    assert pool.loc[learner, "mutation"].isin(["initial", "random", "body"]).all()
    assert (pool.loc[pool["mutation"] == "brain", "episodes"] <= 1).all()   # brain mutants do not learn
    newborn = ~pool.duplicated(["run", "uid"])
    assert (pool.loc[~newborn, "episodes"] == 0).all() and pool.loc[~newborn, "fitness_before_learning"].isna().all()
    assert (pool.loc[learner, "fitness"] >= pool.loc[learner, "fitness_before_learning"]).all()
    # a finished run is not rerun
    again = run(config(budget_episodes=budget, generations=50), tmp_path / "r", evaluate=counting)
    assert again.n_generations_run == 0


@pytest.mark.parametrize("algorithm", ["afpo", "mip", "map-elites"])
def test_selection_replays_from_the_pool_table(tmp_path, algorithm):
    pop = {"map-elites": 8}.get(algorithm, 6)
    run(config(pop_size=pop, generations=6) if algorithm == "afpo" else
        CooptConfig(algorithm, **{**LEARNING, "pop_size": pop, "generations": 6,
                                  "learning": Learning("es", 1, pop_size=2)}), tmp_path / "r")
    pool = rec.load_pool(tmp_path / "r")
    pool["mutation"] = pool["mutation"].astype(str)
    replayed, (checked, reproduced) = replay_pool(algorithm, pool, pool["fitness"].to_numpy(), 10)
    assert checked == reproduced == 3 * 5
    assert (replayed == pool["selected"].to_numpy()).all()


def test_resume_after_sigkill_gives_identical_records(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        sys.path[:0] = [{str(ROOT)!r}, {str(TESTS_DIR)!r}]
        from test_coopt_learning import config
        from test_sweep import toy_evaluate
        from evo.coopt.driver import run_coopt
        def slow(bodies, weights, precision="f64", arch="cpu"):
            time.sleep(0.02)
            return toy_evaluate(bodies, weights, precision, arch)
        run_coopt(config(checkpoint_every=1, generations=9), sys.argv[1], evaluate=slow,
                  progress=False, episodes_per_s=1e4)
    """)
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 180
    while not (out / rec.CHECKPOINT).exists() or rec.stored_generations(out) < 2:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not rec.read_coopt_manifest(out)["complete"]
    resumed = subprocess.run([sys.executable, "-c", script, str(out)], cwd=ROOT,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming at generation" in resumed.stderr
    whole = tmp_path / "whole"
    run(config(checkpoint_every=1, generations=9), whole)
    assert tables(out).keys() == tables(whole).keys()
    for name, table in tables(whole).items():
        assert store.same_table(tables(out)[name], table), name


def test_learning_options_are_checked():
    with pytest.raises(LearningConfigError, match="METHOD:K"):
        Learning.parse("es")
    with pytest.raises(LearningConfigError, match="must be one of afpo, es, grad"):
        Learning.parse("sgd:3")
    with pytest.raises(LearningConfigError, match="K >= 1"):
        Learning.parse("es:0")
    with pytest.raises(LearningConfigError, match="--learn-on"):
        Learning("es", 2, learn_on=("body", "elders"))
    with pytest.raises(LearningConfigError, match="--inheritance"):
        Learning("es", 2, inheritance="darwinian")
    with pytest.raises(CooptConfigError, match="--learning applies to"):
        CooptConfig("control-only", grid=GRID, morphology=int(enumerate_viable(GRID)[5]),
                    learning=Learning("es", 2))
    with pytest.raises(CooptConfigError, match="--budget-episodes must cover"):
        config(budget_episodes=20)
    assert Learning.parse("es:4", learn_on=("random", "body", "body")).learn_on == ("body", "random")
    assert set(np.asarray(MUTATIONS)[Learning("es", 1).learns(np.arange(len(MUTATIONS)))]) == {
        "initial", "random", "body"}


@pytest.mark.slow  # two minutes of CPU: the differentiable simulator over full episodes
def test_a_k_step_gradient_learning_is_k_adam_steps_then_one_evaluation():
    from evo.coopt.fitness import SimulatorFitness
    from evo.trainers.gradient import GradConfig, train_gradient

    rng = np.random.default_rng(2)
    ids = enumerate_viable(GRID)[[10, 60]]
    weights = init_weights(rng, len(ids), GRID)
    evaluate = SimulatorFitness(GRID)
    own = evaluate(ids, weights)[0]
    learning = Learning("grad", 2, lr=0.05)
    learned = learn(learning, GRID, 3, np.zeros((2, 2), np.int64), ids, weights, own, evaluate)
    trained = train_gradient(bodies_from_ids(ids, GRID), ids, seed=3,
                             config=GradConfig(iterations=2, lr=0.05), init_params=weights)
    found = evaluate(ids, trained.best_params)[0]       # the evaluator's value, not the training's
    better = found > own
    np.testing.assert_array_equal(learned.fitness, np.where(better, found, own))
    np.testing.assert_array_equal(learned.weights, np.where(better[:, None], trained.best_params, weights))
    assert learning.episodes_per_learner == 3 and learned.env_steps == int(trained.env_steps.sum())


def test_run_ids_give_the_runs_of_the_whole_invocation(tmp_path):
    run(config(budget_episodes=200, generations=30), tmp_path / "all")
    run(config(budget_episodes=200, generations=30, n_runs=None, run_ids=(0, 2)), tmp_path / "some")
    whole, some = rec.load_pool(tmp_path / "all"), rec.load_pool(tmp_path / "some")
    whole = whole[whole["run"].isin([0, 2])].reset_index(drop=True)
    assert set(some["run"]) == {0, 2} and whole.equals(some)


def test_gradient_learning_is_resumed_only_on_the_same_torch_kernels(tmp_path):
    """Gradient learning rounds per CPU kernel set, so its manifest names torch's and a resume
    on another set is refused in one line (ES learning, which does not, names none)."""
    grad = CooptConfig("afpo", grid=GRID, n_runs=1, generations=2, pop_size=4,
                       learning=Learning("grad", 1))
    manifest = driver._manifest(grad, fitness_source(grad, toy_evaluate), tmp_path)
    assert manifest["torch_capability"] == torch_capability()
    assert "torch_capability" not in driver._manifest(config(), fitness_source(config(), toy_evaluate))
    store.write_manifest(tmp_path, {**manifest, "torch_capability": "ANOTHER"},
                         format=rec.FORMAT, version=rec.FORMAT_VERSION)
    with pytest.raises(CooptConfigError, match=f"torch's ANOTHER CPU kernels and this machine's are "
                                               f"{torch_capability()}"):
        run(grad, tmp_path)
