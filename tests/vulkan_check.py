"""The three drivers on a few small bodies, for comparing one arch with another in f32.

`episodes(arch)` runs an open-loop rollout, `voxtaichi.evaluate_mlp` and a short
`WalkerVectorEnv` episode on the same 8 random 3x3 bodies (fixed seed) and returns their
arrays. Run as a script (`python tests/vulkan_check.py vulkan OUT.npz`) it does so in a fresh
process and saves them, so that tests/test_vulkan.py can use a Vulkan device without
re-initialising its own Taichi runtime; it exits with NO_DEVICE (and the reason on stdout)
when the arch is not available.
"""

from __future__ import annotations

import sys
import time

import numpy as np

N_BODIES = 8            # the forward simulator's smallest capacity
OPEN_LOOP_CONTROL_STEPS = 2   # 10 env steps (5 env steps per control step)
MLP_ENV_STEPS = 10
GYM_ENV_STEPS = 5
NO_DEVICE = 3           # exit status: the arch is not available here


def inputs():
    """(bodies int [8, 3, 3], open-loop actions [8, 2, 9], MLP weights [8, 1417], gym actions
    [5, 8, max actuators]) from a fixed seed."""
    from evo.mlp import init_weights
    from voxtaichi.morphology import bodies_from_ids, enumerate_viable

    rng = np.random.default_rng(23)
    viable = enumerate_viable((3, 3))
    bodies = bodies_from_ids(viable[rng.choice(len(viable), N_BODIES, replace=False)], (3, 3))
    actions = rng.uniform(0.6, 1.6, (N_BODIES, OPEN_LOOP_CONTROL_STEPS, 9))
    weights = init_weights(rng, N_BODIES, (3, 3))
    n_act = int((bodies.reshape(N_BODIES, -1) >= 3).sum(axis=1).max())
    gym_actions = rng.uniform(0.6, 1.6, (GYM_ENV_STEPS, N_BODIES, n_act))
    return bodies, actions, weights, gym_actions


def episodes(arch: str, precision: str = "f32") -> dict:
    """Every driver's arrays on `arch` (keys prefixed open_, mlp_, gym_), and `seconds`."""
    import voxtaichi
    from voxtaichi.gym import WalkerVectorEnv

    bodies, actions, weights, gym_actions = inputs()
    start = time.perf_counter()
    out = {}
    ol = voxtaichi.rollout_open_loop(bodies, actions, precision=precision, arch=arch)
    out.update({f"open_{k}": v for k, v in ol.items()})
    mlp = voxtaichi.evaluate_mlp(bodies, weights, precision=precision, arch=arch,
                                 max_env_steps=MLP_ENV_STEPS, record_positions=True,
                                 return_first_steps=2)
    out.update({f"mlp_{k}": v for k, v in mlp.items()})
    env = WalkerVectorEnv(bodies=list(bodies), max_episode_steps=GYM_ENV_STEPS,
                          precision=precision, arch=arch)
    obs, _ = env.reset(seed=0)
    observations, rewards, terminated, truncated, unstable = [obs], [], [], [], []
    for a in gym_actions:
        obs, reward, term, trunc, info = env.step(a)
        observations.append(obs)
        rewards.append(reward)
        terminated.append(term)
        truncated.append(trunc)
        unstable.append(info["unstable"])
    env.close()
    out.update(gym_obs=np.stack(observations), gym_rewards=np.stack(rewards),
               gym_terminated=np.stack(terminated), gym_truncated=np.stack(truncated),
               gym_unstable=np.stack(unstable))
    out["seconds"] = np.float64(time.perf_counter() - start)
    return out


def main(argv: list[str]) -> int:
    arch, path = argv
    from voxtaichi import runtime
    try:
        runtime.ensure(arch, "f32")
    except Exception as err:          # no device, no driver, no loader: say why, then skip
        print(f"no {arch} device: {type(err).__name__}: {err}".splitlines()[0], flush=True)
        return NO_DEVICE
    import taichi as ti
    device = ti.lang.impl.current_cfg().arch.name
    out = episodes(arch)
    np.savez(path, device=device, **out)
    print(f"{arch} ({device}): {float(out['seconds']):.1f} s after initialisation", flush=True)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[1]))
    sys.exit(main(sys.argv[1:]))
