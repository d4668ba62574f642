"""voxtaichi: EvoGym-faithful batched soft-robot simulator in Taichi."""

from voxtaichi.rollout import evaluate_mlp, rollout_open_loop

__all__ = ["evaluate_mlp", "rollout_open_loop"]
