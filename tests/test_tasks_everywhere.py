"""Every task by name, everywhere: the Gymnasium ids, the evaluators, the controller's width, the
CLI, the records (task and version in every manifest, resume refusing another task), the
analyses and the renderer; and the design spaces beyond 3x3 that EvoGym's tasks are run on."""

import json

import gymnasium
import numpy as np
import pytest

import cli
import voxtaichi
import voxtaichi.gym  # noqa: F401  (registers the ids)
from evo import mlp
from evo.coopt.algorithms import CooptConfig, CooptConfigError
from evo.coopt.driver import run_coopt
from evo.evaluators import TaskMismatchError
from evo.landscape.sweep import SweepConfig, run_sweep, select_ids
from evo.landscape.verify import reevaluate_landscape
from voxtaichi import morphology
from voxtaichi.mlp import mlp_dims
from voxtaichi.render import FrameConfig, Renderer
from voxtaichi.tasks import rules
from voxtaichi.tasks.suite import UnknownTaskError, get_task, task_names

BODY = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])


def _one_line_error(capsys, argv) -> str:
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 2 and len(errors) == 1 and "Traceback" not in err, err
    return errors[0]


# ---------------------------------------------------------------------- by name
def test_every_task_has_a_gymnasium_id_with_its_time_limit():
    for name in task_names():
        spec = gymnasium.spec(f"voxtaichi/{name}")
        assert spec.max_episode_steps == get_task(name).horizon
    env = gymnasium.make("voxtaichi/UpStepper-v0", body=BODY)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (get_task("UpStepper-v0").observation_dim(16),) == (46,)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert set(info) >= {"reached_goal", "tipped"} and np.isfinite(reward)


def test_random_goals_come_from_the_episode_seed():
    def goals(seed):
        env = gymnasium.make("voxtaichi/BidirectionalWalker-v0", body=BODY)
        obs, _ = env.reset(seed=seed)
        return obs[-2]                                  # the first goal's x
    assert goals(3) == goals(3)
    assert len({goals(s) for s in range(8)}) > 1
    assert rules.draw_goals(5) == rules.draw_goals(5)
    drawn = rules.draw_goals(5)
    assert all(20 <= g < 50 for g in drawn)
    walk = np.abs(np.diff([rules.GOAL_FIRST, *drawn])).cumsum()
    assert walk[-1] >= rules.GOAL_TRAVEL and (len(walk) == 1 or walk[-2] < rules.GOAL_TRAVEL)


def test_unknown_tasks_are_named_with_the_tasks_there_are(capsys):
    with pytest.raises(UnknownTaskError, match="Walker-v0, Jumper-v0"):
        get_task("Walkr-v0")
    err = _one_line_error(capsys, ["simulate", "--task", "Walkr-v0"])
    assert "unknown task 'Walkr-v0'" in err and "UpStepper-v0" in err


def test_the_controller_is_sized_for_grid_and_task():
    assert mlp_dims("3x3").n_params == 1417
    up = mlp_dims("3x3", task="UpStepper-v0")
    assert (up.obs_dim, up.n_params) == (46, 32 * 46 + 32 + 9 * 32 + 9)
    weights = np.zeros((1, up.n_params))
    out = voxtaichi.evaluate_mlp(BODY[None], weights, task="UpStepper-v0", max_env_steps=10)
    assert out["env_steps"][0] == 10
    with pytest.raises(ValueError, match="on Walker-v0"):
        voxtaichi.evaluate_mlp(BODY[None], weights, max_env_steps=10)
    # the paper's body-sized network counts the task's sensors among its inputs
    tee = np.array([[3, 3, 3], [3, 3, 3], [0, 3, 0]])
    n = voxtaichi.bodies.compile_body(tee).n_points
    used = mlp.body_used_mask(tee, task="UpStepper-v0")
    w1 = used[:up.hidden_dim * up.obs_dim].reshape(up.hidden_dim, up.obs_dim)[0]
    assert n < 16 and w1.sum() == get_task("UpStepper-v0").observation_dim(n)
    assert w1[-11:].all() and not w1[3 + 2 * n:3 + 32].any()          # floor kept, padding not


def test_episodes_last_the_tasks_horizon():
    for name in ("Climber-v0", "Flipper-v0"):
        out = voxtaichi.rollout_open_loop(BODY[None], np.ones((1, 200, 9)), task=name)
        assert out["rewards"].shape[1] == get_task(name).horizon


def test_the_renderer_draws_the_tasks_world():
    task = get_task("UpStepper-v0")
    config = FrameConfig(width=400, height=200, voxel_px=10, ground_px=20, supersample=1)
    renderer = Renderer(BODY, config, task)
    compiled = voxtaichi.bodies.compile_bodies(BODY[None], start=task.start_cell)
    positions = compiled.positions[0, :compiled.n_points[0]]
    # the first step of UpStepper-v0 rises at world column 20: camera on x = 2.0
    frame = renderer.frame(positions, camera_x=2.0, camera_y=0.1)
    from voxtaichi.render import COLORS
    fixed = (frame == COLORS[1]).all(axis=2)              # fixed voxels are drawn rigid-black
    top_on_step = np.flatnonzero(fixed[:, 200 + 15]).min()     # x = 2.15
    top_before = np.flatnonzero(fixed[:, 200 - 15]).min()      # x = 1.85
    assert top_before - top_on_step == 10                 # one voxel (10 px) higher
    assert renderer.goal_x == pytest.approx(6.9)


# ---------------------------------------------------------------------- records
def test_a_sweep_records_its_task_and_refuses_another(tmp_path):
    config = SweepConfig(grid="2x2", task="Jumper-v0", generations=2, pop_size=3, limit=3,
                         save_controllers=True)
    run_sweep(config, tmp_path / "s", progress=False, log=lambda _: None)
    manifest = json.loads((tmp_path / "s" / "manifest.json").read_text())
    assert manifest["task"] == {"name": "Jumper-v0", "version": 1}
    table = reevaluate_landscape(tmp_path / "s", sample=None)
    assert (table["difference"] == 0).all()                # re-run on the sweep's own task
    other = SweepConfig(grid="2x2", generations=2, pop_size=3, limit=3, save_controllers=True)
    with pytest.raises(TaskMismatchError, match="task Jumper-v0 .* not Walker-v0"):
        run_sweep(other, tmp_path / "s", progress=False, log=lambda _: None)
    with pytest.raises(CooptConfigError, match="Jumper-v0"):
        run_coopt(CooptConfig(algorithm="morph-only", grid="2x2", landscape=str(tmp_path / "s"),
                              n_runs=1, generations=2), tmp_path / "m", progress=False)


def test_a_coopt_records_its_task_and_refuses_another(tmp_path):
    config = CooptConfig(algorithm="afpo", grid="2x2", task="Balancer-v0", n_runs=1,
                         generations=2, pop_size=3)
    run_coopt(config, tmp_path / "c", progress=False)
    manifest = json.loads((tmp_path / "c" / "manifest.json").read_text())
    assert manifest["task"] == {"name": "Balancer-v0", "version": 1}
    assert manifest["n_params"] == mlp_dims("2x2", task="Balancer-v0").n_params
    walker = CooptConfig(algorithm="afpo", grid="2x2", n_runs=1, generations=2, pop_size=3)
    assert "task" not in walker.to_dict()                  # Walker-v0 configs as they were
    with pytest.raises(TaskMismatchError, match="Balancer-v0"):
        run_coopt(walker, tmp_path / "c", progress=False)


def test_bodies_too_large_for_a_tasks_world_are_refused(capsys):
    from voxtaichi.bodies import check_grid_fits
    with pytest.raises(ValueError, match="7x7 bodies do not fit Climber-v0's world"):
        check_grid_fits((7, 7), get_task("Climber-v0"))
    check_grid_fits((5, 5), get_task("Climber-v0"))
    wide = "/".join([",".join(["3"] * 7)] * 2)              # 2 x 7: wider than the pipe
    err = _one_line_error(capsys, ["simulate", "--task", "Climber-v0", "--body", wide])
    assert "overlaps the task's terrain" in err


# ---------------------------------------------------------------------- design spaces
def test_each_grid_names_its_viability_rule():
    assert morphology.viability_actuators((3, 3)) == 3 and morphology.viability_actuators((5, 5)) == 1
    one = np.zeros((5, 5), int)
    one[2, 1:4] = (1, 3, 1)
    assert morphology.is_viable(one) and not morphology.is_viable(one[1:4, 1:4])
    assert "EvoGym's rule" in morphology.viability_rule((5, 5))
    with pytest.raises(morphology.NotEnumerableError, match="5\\^16 bodies"):
        morphology.enumerate_viable("4x4")


def test_the_batched_flood_fill_agrees_with_the_one_body_one():
    rng = np.random.default_rng(4)
    bodies = rng.integers(0, 5, (4000, 4, 4))
    batched = morphology.is_viable(bodies, 1)
    one_by_one = [b.any() and morphology._n_groups(b != 0) == 1 and (b >= 3).any()
                  for b in bodies]
    assert batched.tolist() == one_by_one and 0.2 < batched.mean() < 0.9


def test_neighbours_on_a_sampled_space_are_its_viable_one_voxel_edits():
    ids = morphology.sample_viable_ids("4x4", 5, np.random.default_rng(0))
    offsets, found = morphology.neighbours(ids, "4x4")
    for i, mid in enumerate(ids):
        body = morphology.body_from_id(mid, "4x4").reshape(-1)
        edits = []
        for cell in range(16):
            for code in range(5):
                if code != body[cell]:
                    edit = body.copy()
                    edit[cell] = code
                    edits.append(edit.reshape(4, 4))
        viable = morphology.is_viable(np.stack(edits))
        expect = np.sort(morphology.morphology_ids(np.stack(edits)[viable]))
        assert found[offsets[i]:offsets[i + 1]].tolist() == expect.tolist()


def test_sweeps_of_sampled_spaces_draw_evogym_bodies_reproducibly():
    a = select_ids(SweepConfig(grid="5x5", sample=20, seed=1))
    assert a.tolist() == select_ids(SweepConfig(grid="5x5", sample=20, seed=1)).tolist()
    assert len(set(a.tolist())) == 20 and np.all(np.diff(a) > 0)
    assert morphology.is_viable(morphology.bodies_from_ids(a, "5x5")).all()
    with pytest.raises(ValueError, match="too many to enumerate"):
        select_ids(SweepConfig(grid="5x5"))


def test_analyses_of_the_whole_space_refuse_a_sampled_one(tmp_path):
    from analysis.report import analyze
    run_sweep(SweepConfig(grid="4x4", sample=4, generations=2, pop_size=3), tmp_path / "s",
              progress=False, log=lambda _: None)
    results, skipped, _ = analyze("all", tmp_path / "s", out_dir=tmp_path / "a")
    assert "ranking" in {r.name for r in results}
    for name in ("distribution", "ruggedness"):
        assert "swept over a sample" in skipped[name]
    with pytest.raises(ValueError, match="ruggedness needs every body of the design space"):
        analyze("ruggedness", tmp_path / "s", out_dir=tmp_path / "a")


def test_co_optimization_on_a_sampled_space_draws_its_random_bodies(tmp_path):
    config = CooptConfig(algorithm="map-elites", grid="4x4", n_runs=1, generations=3, pop_size=4)
    assert config.n_cells == 16 * 17 // 2                 # one actuator is viable on 4x4
    run_coopt(config, tmp_path / "c", progress=False)
    from evo.coopt.records import load_pool
    pool = load_pool(tmp_path / "c")
    bodies = morphology.bodies_from_ids(pool["body_id"].to_numpy(), "4x4")
    assert morphology.is_viable(bodies).all() and len(set(pool["body_id"])) > 3


def test_bodies_of_different_sizes_share_a_batch_and_run_as_alone():
    small = np.array([[3, 3, 3], [3, 0, 3], [3, 0, 3]])
    tall = np.full((5, 4), 4)
    tall[0, 0] = 0
    actions = np.random.default_rng(0).uniform(0.6, 1.6, (2, 20, 20))
    mixed = voxtaichi.rollout_open_loop([small, tall], actions, task="UpStepper-v0")
    for i, (body, own) in enumerate([(small, actions[:1, :, :9]), (tall, actions[1:])]):
        alone = voxtaichi.rollout_open_loop(body[None], own, task="UpStepper-v0")
        n = int(np.isfinite(alone["positions"][0, 0, :, 0]).sum())
        assert np.array_equal(mixed["positions"][i][:, :n], alone["positions"][0][:, :n])
        assert np.array_equal(mixed["rewards"][i], alone["rewards"][0], equal_nan=True)
    with pytest.raises(ValueError, match="one size per batch"):
        voxtaichi.evaluate_mlp([small, tall], np.zeros((2, 10)))
