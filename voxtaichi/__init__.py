"""voxtaichi: EvoGym-faithful batched soft-robot simulator in Taichi.

`evaluate_mlp` and `rollout_open_loop` are loaded on first use, so that modules which need no
simulation (`voxtaichi.morphology`, and through it `analysis`) import without starting Taichi.
"""

__all__ = ["evaluate_mlp", "rollout_open_loop"]


def __getattr__(name):
    if name in __all__:
        from voxtaichi import rollout
        return getattr(rollout, name)
    raise AttributeError(f"module 'voxtaichi' has no attribute {name!r}")
