"""Taichi runtime selection: one (arch, precision) at a time for the whole process.

Taichi literals take the runtime's default float type, so an honest f32 simulation needs
`default_fp=f32`; switching precision or arch therefore re-initialises Taichi, which invalidates
fields of earlier simulators (they check `generation` and refuse to run).
"""

from __future__ import annotations

import os

import taichi as ti

PRECISIONS = {"f64": ti.f64, "f32": ti.f32}
ARCHS = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "metal": ti.metal, "gpu": ti.gpu}

_current: tuple[str, str, bool] | None = None
generation = 0


def real_type(precision: str):
    """The Taichi float type of a precision name ("f64" or "f32")."""
    try:
        return PRECISIONS[precision]
    except KeyError:
        raise ValueError(f"precision must be one of {sorted(PRECISIONS)}, got {precision!r}") from None


def ensure(arch: str = "cpu", precision: str = "f64", debug: bool = False) -> int:
    """Initialise Taichi for (arch, precision) unless it already is; returns the generation.

    Raises:
        ValueError: unknown arch or precision name, or an arch this machine lacks.
    """
    global _current, generation
    if arch not in ARCHS:
        raise ValueError(f"arch must be one of {sorted(ARCHS)}, got {arch!r}")
    real = real_type(precision)
    wanted = (arch, precision, debug)
    if _current != wanted:
        threads = int(os.environ.get("VOXTAICHI_THREADS", "0")) or None
        kwargs = dict(arch=ARCHS[arch], default_fp=real, default_ip=ti.i32, fast_math=False,
                      debug=debug, log_level=ti.WARN)
        if threads and arch == "cpu":
            kwargs["cpu_max_num_threads"] = threads
        ti.init(**kwargs)
        actual = ti.lang.impl.current_cfg().arch
        if arch != "gpu" and actual != ARCHS[arch]:
            _current = None
            raise ValueError(f"arch {arch!r} is not available on this machine (Taichi would "
                               f"fall back to {actual.name}); use arch='cpu'")
        _current = wanted
        generation += 1
    return generation


def current() -> tuple[str, str] | None:
    """(arch, precision) of the live runtime, or None before the first `ensure`."""
    return None if _current is None else _current[:2]
