"""Tasks computed read-only from simulator state: the `Task` protocol, the episode tally
(`Episodes`) every task shares, and Walker-v0 (`voxtaichi.tasks.walker.WALKER`, the default)."""

from voxtaichi.tasks.base import Episodes, StepOutcome, Task

__all__ = ["Episodes", "StepOutcome", "Task"]
