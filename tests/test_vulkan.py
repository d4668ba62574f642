"""The SPIR-V path on a Vulkan device (Mesa's software llvmpipe where there is no GPU), f32.

Taichi's vulkan backend compiles the same kernels through its SPIR-V code generator, which
only f32 supports (f64 is refused up front). llvmpipe stops every shader invocation's loops
after 65,535 iterations in all, silently (one env step of a 3x3 robot is about 28,000), so a
kernel that ran several env steps would end early and its robots read as unstable: this test
checks that every requested env step of the three drivers really ran (one env step per kernel
launch on SPIR-V archs, `voxtaichi.runtime.env_steps_per_kernel`) and that the results equal
the CPU's f32 run within round-off.

The Vulkan run is a subprocess (`tests/vulkan_check.py`): Taichi has one runtime per process,
and this one keeps the CPU's. Without a Vulkan device the test skips, saying why; with the
environment variable CI set (`.ci/run` sets it and installs Mesa's driver) it fails instead.
Cold (kernel compilation on llvmpipe) it took 103-113 s on 2 cores, warm (Taichi's offline
cache) 31-39 s.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from vulkan_check import GYM_ENV_STEPS, MLP_ENV_STEPS, NO_DEVICE, OPEN_LOOP_CONTROL_STEPS, episodes

ROOT = Path(__file__).resolve().parents[1]

# f32 round-off: the CPU (LLVM) and a SPIR-V device compile the same formulas to different
# instruction sequences (operation order, fused multiply-adds, tanh/exp/sqrt implementations),
# so positions differ by a few f32 ulps per substep and the chaotic dynamics (contacts) grow
# that slowly. Measured on llvmpipe, these 8 bodies: positions 2e-7 after 2 env steps, 7e-7
# after 10 (|positions| <= 0.44, where f32's ulp is 3e-8), observations 1e-5 (they include
# velocities), rewards 8e-8, fitness 1.5e-7. The bounds below are 14-20x those, and
# POSITION_TOL is 100x below what any robot's points move in one env step here (>= 1.1e-3): a
# skipped or repeated env step, or a real difference in the physics, cannot hide under them.
POSITION_TOL = 1e-5
REWARD_TOL = 2 * POSITION_TOL   # a reward is a difference of two centres of mass
OBS_TOL = 2e-4                  # observations and the MLP's actions (tanh of them)


def _in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@pytest.fixture(scope="module")
def vulkan(tmp_path_factory):
    path = tmp_path_factory.mktemp("vulkan") / "vulkan.npz"
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "vulkan_check.py"), "vulkan",
                           str(path)], cwd=ROOT, capture_output=True, text=True, timeout=900)
    if proc.returncode == NO_DEVICE:
        reason = (proc.stdout.strip().splitlines() or ["no Vulkan device"])[-1]
        hint = ("; install Mesa's software driver: apt-get install mesa-vulkan-drivers "
                "libvulkan1 (as .ci/run does)")
        if _in_ci():
            pytest.fail(f"CI is set but {reason}{hint}")
        pytest.skip(reason + hint)
    assert proc.returncode == 0, (proc.stdout[-3000:], proc.stderr[-3000:])
    return dict(np.load(path))


@pytest.fixture(scope="module")
def cpu():
    return episodes("cpu")


def _assert_close(got, want, tol, what):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    assert got.shape == want.shape, what
    assert np.array_equal(np.isnan(got), np.isnan(want)), f"{what}: NaN pattern differs"
    err = np.nanmax(np.abs(got - want)) if np.isfinite(want).any() else 0.0
    assert err <= tol, f"{what}: max |vulkan - cpu| = {err:.2e} > {tol:.0e}"


def test_open_loop_runs_every_step_and_equals_cpu(vulkan, cpu):
    n_env = 5 * OPEN_LOOP_CONTROL_STEPS
    assert (cpu["open_done_at"] == -1).all() and (cpu["open_env_steps"] == n_env).all()
    np.testing.assert_array_equal(vulkan["open_env_steps"], cpu["open_env_steps"])
    np.testing.assert_array_equal(vulkan["open_done_at"], cpu["open_done_at"])
    _assert_close(vulkan["open_positions"], cpu["open_positions"], POSITION_TOL, "positions")
    _assert_close(vulkan["open_rewards"], cpu["open_rewards"], REWARD_TOL, "rewards")
    _assert_close(vulkan["open_fitness"], cpu["open_fitness"], n_env * REWARD_TOL, "fitness")


def test_evaluate_mlp_runs_every_step_and_equals_cpu(vulkan, cpu):
    assert (cpu["mlp_done_at"] == -1).all() and (cpu["mlp_env_steps"] == MLP_ENV_STEPS).all()
    np.testing.assert_array_equal(vulkan["mlp_env_steps"], cpu["mlp_env_steps"])
    np.testing.assert_array_equal(vulkan["mlp_done_at"], cpu["mlp_done_at"])
    _assert_close(vulkan["mlp_first_obs"], cpu["mlp_first_obs"], OBS_TOL, "first observations")
    _assert_close(vulkan["mlp_first_actions"], cpu["mlp_first_actions"], OBS_TOL,
                  "first actions")
    _assert_close(vulkan["mlp_positions"], cpu["mlp_positions"], POSITION_TOL, "positions")
    _assert_close(vulkan["mlp_fitness"], cpu["mlp_fitness"], MLP_ENV_STEPS * REWARD_TOL,
                  "fitness")


def test_gym_episode_runs_every_step_and_equals_cpu(vulkan, cpu):
    assert not cpu["gym_terminated"].any() and not cpu["gym_unstable"].any()
    assert cpu["gym_truncated"][-1].all() and not cpu["gym_truncated"][:-1].any()
    for key in ("gym_terminated", "gym_unstable", "gym_truncated"):
        np.testing.assert_array_equal(vulkan[key], cpu[key], err_msg=key)
    assert vulkan["gym_obs"].shape[0] == GYM_ENV_STEPS + 1
    _assert_close(vulkan["gym_obs"], cpu["gym_obs"], OBS_TOL, "observations")
    _assert_close(vulkan["gym_rewards"], cpu["gym_rewards"], REWARD_TOL, "rewards")


# --- without a device: the precision rule and the per-arch kernel length -----------------------

@pytest.mark.parametrize("arch", ["vulkan", "metal"])
def test_f64_on_a_spirv_arch_is_refused_up_front_naming_f32(arch):
    from voxtaichi import runtime
    with pytest.raises(runtime.PrecisionUnsupportedError, match="f32") as info:
        runtime.check_names(arch, "f64")
    assert isinstance(info.value, ValueError) and "\n" not in str(info.value)
    runtime.check_names(arch, "f32")
    assert runtime.supported_precisions(arch) == ("f32",)
    assert runtime.supported_precisions("cpu") == ("f64", "f32")
    assert runtime.supported_precisions("cuda") == ("f64", "f32")


def test_cli_reports_f64_on_vulkan_in_one_line():
    proc = subprocess.run([sys.executable, str(ROOT / "cli.py"), "simulate", "--body",
                           "3,3,3/3,0,3/3,0,3", "--arch", "vulkan"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "'f32'" in lines[0], proc.stderr[-2000:]


def test_env_steps_per_kernel_is_one_on_spirv_archs_only():
    from voxtaichi import runtime
    assert runtime.env_steps_per_kernel("vulkan") == runtime.env_steps_per_kernel("metal") == 1
    assert runtime.env_steps_per_kernel("cpu") is None
    assert runtime.env_steps_per_kernel("cuda") is None


def test_one_env_step_per_launch_equals_one_launch_bit_for_bit(monkeypatch):
    """The SPIR-V launch pattern, run on the CPU: `Simulator.step` split into one kernel launch
    per env step gives the same states and history, to the bit, as one launch."""
    from voxtaichi.bodies import compile_bodies, grid_capacity
    from voxtaichi.physics import simulator
    from voxtaichi.physics.simulator import Simulator
    from vulkan_check import inputs

    launches = []
    kernel = simulator._advance
    monkeypatch.setattr(simulator, "_advance",
                        lambda *args: (launches.append(args[1]), kernel(*args))[1])

    bodies, actions, _, _ = inputs()
    batch = compile_bodies(bodies)
    cells = np.where(batch.actuator_cells >= 0, batch.actuator_cells, 0)
    acts = np.stack([np.take_along_axis(actions[:, k], cells, axis=1)
                     for k in range(actions.shape[1])], axis=1)
    results = []
    for per_launch in (None, 1):
        dims = grid_capacity(batch.grid)
        sim = Simulator(len(bodies), *dims, precision="f32", max_steps_per_call=10,
                        max_actions=dims[2])
        sim.load(batch)
        sim.env_steps_per_kernel = per_launch
        sim.set_actions(acts)
        history = sim.step(10, 5)
        sim.set_actions(acts[:, :1])
        history2 = sim.step(3, 5)
        results.append((history, history2, sim.get_state()))
    assert launches == [10, 3] + [1] * 13          # env steps of each launch
    (h1, g1, s1), (h2, g2, s2) = results
    assert np.array_equal(h1, h2) and np.array_equal(g1, g2)
    assert all(np.array_equal(s1[k], s2[k]) for k in s1)
    assert (s1["status"][:len(bodies), 1] == 13).all()
