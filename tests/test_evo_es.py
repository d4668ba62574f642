"""evo.trainers.es: the PGPE trainer's protocol, budget, body masks, determinism and progress."""

import numpy as np
import pytest

from evo.landscape.sweep import SweepConfig, SweepConfigError, run_sweep
from evo.mlp import body_used_mask
from evo.trainers.afpo import train_controllers
from evo.trainers.es import PGPE, ESConfig
from voxtaichi.morphology import bodies_from_ids, enumerate_viable

GRID = "2x2"
IDS = enumerate_viable(GRID)[:4]


def toy(bodies, weights, precision="f64", arch="cpu"):
    """Smooth per-row objective with a body-dependent optimum."""
    code = bodies.reshape(len(bodies), -1).astype(np.float64) @ (np.arange(bodies[0].size) + 1.0)
    target = 0.3 * np.cos(np.arange(weights.shape[1])[None, :] * (0.1 + 0.01 * code[:, None]))
    return {"fitness": -np.mean((weights - target) ** 2, axis=1) * 100,
            "env_steps": np.full(len(weights), 500)}


def test_budget_equals_afpo_and_samples_are_symmetric_on_the_bodys_network():
    cfg = ESConfig(pop_size=6, generations=3)
    assert ESConfig().episodes_per_morphology == 6299
    opt = PGPE(GRID, cfg)
    state = opt.init(IDS, seed=0)
    used = np.array([body_used_mask(b) for b in bodies_from_ids(IDS, GRID)])
    shapes = []
    while not opt.done(state):
        cands, state = opt.ask(state)
        shapes.append(cands.weights.shape[1])
        w = cands.weights
        center = (w[:, 0] + w[:, 1]) / 2
        np.testing.assert_allclose((w[:, 2] + w[:, 3]) / 2, center, atol=1e-15)
        assert np.all(w[~np.broadcast_to(used[:, None], w.shape)] == 0)
        if shapes[-1] == 7:
            np.testing.assert_allclose(w[:, -1], center, atol=1e-15)
        state, metrics = opt.tell(state, cands, toy(np.repeat(bodies_from_ids(IDS, GRID), w.shape[1], 0),
                                                    w.reshape(-1, w.shape[2]))["fitness"].reshape(w.shape[:2]))
    assert shapes == [6, 7, 7] and sum(shapes) == cfg.episodes_per_morphology
    with pytest.raises(ValueError, match="latest ask"):
        opt.tell(state, cands, np.zeros((4, 7)))
    with pytest.raises(ValueError, match="even"):
        ESConfig(pop_size=5)


def test_pgpe_climbs_is_deterministic_and_ignores_batch_neighbours():
    bodies = bodies_from_ids(IDS, GRID)
    cfg = ESConfig(pop_size=10, generations=30)
    together = train_controllers(bodies, IDS, toy, seed=1, config=cfg)
    curve = together.fitness_per_generation
    assert curve.shape == (4, 30) and np.all(np.diff(curve, axis=1) >= 0)
    assert np.all(curve[:, -1] > curve[:, 0] + 0.5)
    alone = train_controllers(bodies[2:3], IDS[2:3], toy, seed=1, config=cfg)
    np.testing.assert_array_equal(alone.best_weights[0], together.best_weights[2])
    np.testing.assert_array_equal(alone.fitness_per_generation[0], curve[2])
    np.testing.assert_array_equal(toy(bodies, together.best_weights)["fitness"], together.best_fitness)
    assert together.n_episodes == 4 * cfg.episodes_per_morphology


def test_sweep_with_pgpe_names_it_and_refuses_to_mix_trainers(tmp_path):
    config = SweepConfig(grid=GRID, trainer="pgpe", generations=3, pop_size=4, limit=3)
    run_sweep(config, tmp_path, evaluate=toy, progress=False, log=lambda _: None, episodes_per_s=1e3)
    from evo.landscape import records
    assert records.read_manifest(tmp_path)["trainer"]["name"] == "pgpe"
    with pytest.raises(SweepConfigError, match="'pgpe' version 1.*'afpo-paper'"):
        run_sweep(SweepConfig(grid=GRID, generations=3, pop_size=4, limit=3), tmp_path, evaluate=toy,
                  progress=False, log=lambda _: None, episodes_per_s=1e3)
    with pytest.raises(ValueError, match="unknown trainer"):
        SweepConfig(trainer="cmaes")
