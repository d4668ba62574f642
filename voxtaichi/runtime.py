"""Taichi runtime selection: one (arch, precision) at a time for the whole process.

Taichi literals take the runtime's default float type, so an honest f32 simulation needs
`default_fp=f32`; switching precision or arch therefore re-initialises Taichi, which invalidates
fields of earlier simulators (they check `generation` and refuse to run). Taichi itself is
imported on first use, so the names below (e.g. for command-line choices) cost nothing.
"""

from __future__ import annotations

import os

PRECISION_NAMES = ("f64", "f32")
ARCH_NAMES = ("cpu", "cuda", "vulkan", "metal", "gpu")
THREADS_ENV = "VOXTAICHI_THREADS"  # Taichi CPU threads of this process (unset or 0: all cores)

_current: tuple[str, str, bool] | None = None
generation = 0


def check_names(arch: str = "cpu", precision: str = "f64") -> None:
    """Refuse an unknown arch or precision name (without starting Taichi).

    Raises:
        ValueError: naming the allowed values.
    """
    if precision not in PRECISION_NAMES:
        raise ValueError(f"precision must be one of {sorted(PRECISION_NAMES)}, got {precision!r}")
    if arch not in ARCH_NAMES:
        raise ValueError(f"arch must be one of {sorted(ARCH_NAMES)}, got {arch!r}")


def real_type(precision: str):
    """The Taichi float type of a precision name ("f64" or "f32")."""
    import taichi as ti

    check_names(precision=precision)
    return ti.f64 if precision == "f64" else ti.f32


def ensure(arch: str = "cpu", precision: str = "f64", debug: bool = False) -> int:
    """Initialise Taichi for (arch, precision) unless it already is; returns the generation.

    Raises:
        ValueError: unknown arch or precision name, or an arch this machine lacks.
    """
    import taichi as ti

    global _current, generation
    check_names(arch, precision)
    wanted = (arch, precision, debug)
    if _current != wanted:
        threads = int(os.environ.get(THREADS_ENV, "0")) or None
        ti_arch = getattr(ti, arch)
        kwargs = dict(arch=ti_arch, default_fp=real_type(precision), default_ip=ti.i32,
                      fast_math=False, debug=debug, log_level=ti.WARN)
        if threads and arch == "cpu":
            kwargs["cpu_max_num_threads"] = threads
        ti.init(**kwargs)
        actual = ti.lang.impl.current_cfg().arch
        if arch != "gpu" and actual != ti_arch:
            _current = None
            raise ValueError(f"arch {arch!r} is not available on this machine (Taichi would "
                             f"fall back to {actual.name}); use arch='cpu'")
        _current = wanted
        generation += 1
    return generation
