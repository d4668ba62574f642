"""Taichi runtime selection: one (arch, precision) at a time for the whole process.

Taichi literals take the runtime's default float type, so an honest f32 simulation needs
`default_fp=f32`; switching precision or arch therefore re-initialises Taichi, which invalidates
fields of earlier simulators (they check `generation` and refuse to run). Taichi itself is
imported on first use, so the names below (e.g. for command-line choices) cost nothing.

Precision per arch: Taichi 1.7's SPIR-V code generator (archs vulkan, metal, opengl, gles) has
no f64 tanh, exp, log, pow or trigonometry, which the physics needs, so those archs run f32 only
(f64 is refused up front, `PrecisionUnsupportedError`); cpu and cuda run both. Mesa's software
Vulkan device (llvmpipe) silently stops a shader invocation's loops after 65,535 iterations in
all, about two env steps of a 3x3 robot, so SPIR-V archs run one env step per kernel launch
(`env_steps_per_kernel`).
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import time
import weakref
from pathlib import Path
from typing import Iterator

PRECISION_NAMES = ("f64", "f32")
ARCH_NAMES = ("cpu", "cuda", "vulkan", "metal", "gpu")
SPIRV_ARCHS = ("vulkan", "metal", "opengl", "gles")  # Taichi's SPIR-V code generator: f32 only
SPIRV_ENV_STEPS_PER_KERNEL = 1   # env steps per kernel launch there (llvmpipe's loop budget)
THREADS_ENV = "VOXTAICHI_THREADS"  # Taichi CPU threads of this process (unset or 0: all cores)

# The one estimate of what a first run waits for while Taichi compiles kernels (then cached on
# disk in ~/.cache/taichi, so later runs load them in about a second), until this machine has
# measured its own (`first_call`). Measured on an empty cache (TI_OFFLINE_CACHE_FILE_PATH
# pointing at a new folder) on a 2-core AMD EPYC with AVX-512, 2026-12-24, with a second job on
# the machine: `simulate` 9.4 s in all (1.0 s cached), `grad train --iterations 1 --horizon 10`
# 24.5 s (4.2 s cached); a newcomer's measure on another such machine: 7.8 s. Machines of this
# project differ by up to 8x in speed.
COMPILE_SECONDS = {"forward": "5 to 20 s", "differentiable": "15 to 60 s"}
COMPILED_AFTER_S = 2.0   # a first call this long compiled its kernels (loading cached ones took
#                          0.7 to 1.0 s where the estimate above was measured)
CACHE_ENV = "VOXTAICHI_CACHE"
COMPILE_RECORD = "compile-seconds.json"  # this machine's measured compile times, in the cache
_DRIVERS = {"forward": "simulator's", "differentiable": "differentiable simulator's"}
_first_calls: set = set()


def cache_dir() -> Path:
    """``$VOXTAICHI_CACHE``, else ``~/.cache/voxtaichi``: what the project keeps between runs."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "voxtaichi")


def _measured() -> dict:
    try:
        return json.loads((cache_dir() / COMPILE_RECORD).read_text())
    except (OSError, ValueError):
        return {}


def compile_note(driver: str = "forward") -> str:
    """What a command says before its first simulation: the kernels a first run compiles and
    how long that took when this machine last compiled them, or ``COMPILE_SECONDS``."""
    measured = _measured().get(driver)
    if isinstance(measured, dict) and "seconds" in measured:
        took = f"{measured['seconds']:.0f} s when this machine last did ({measured.get('date', '?')})"
    else:
        took = f"{COMPILE_SECONDS[driver]} on 2 cores"
    return f"the first run compiles the {_DRIVERS[driver]} kernels: {took}, then cached on disk"


@contextlib.contextmanager
def first_call(driver: str, key) -> Iterator[None]:
    """Times the first call of a kernel configuration ``key`` in this process; one that took
    ``COMPILED_AFTER_S`` or more compiled, and this machine's record of ``driver`` says so."""
    if key in _first_calls:
        yield
        return
    _first_calls.add(key)
    start = time.perf_counter()
    yield
    seconds = time.perf_counter() - start
    if seconds >= COMPILED_AFTER_S:
        record = _measured()
        record[driver] = {"seconds": round(seconds, 1), "date": datetime.date.today().isoformat()}
        with contextlib.suppress(OSError):          # a read-only home: no record, no failure
            cache_dir().mkdir(parents=True, exist_ok=True)
            (cache_dir() / COMPILE_RECORD).write_text(json.dumps(record, indent=1) + "\n")

_current: tuple[str, str, bool] | None = None
generation = 0
_live_ndarrays: weakref.WeakSet = weakref.WeakSet()  # this program's ndarrays still referenced


class PrecisionUnsupportedError(ValueError):
    """The arch cannot run the precision (f64 on a SPIR-V arch); the message names f32."""


def supported_precisions(arch: str) -> tuple[str, ...]:
    """Precisions an arch runs: f32 only on SPIR-V archs, both elsewhere ("gpu" is whichever
    arch Taichi picks, so it is checked once that is known)."""
    return ("f32",) if arch in SPIRV_ARCHS else PRECISION_NAMES


def _check_precision(arch: str, precision: str, named: str | None = None) -> None:
    if precision not in supported_precisions(arch):
        via = f" (Taichi picked {arch} for arch={named!r})" if named and named != arch else ""
        raise PrecisionUnsupportedError(
            f"arch {arch!r}{via} runs precision 'f32' only (Taichi 1.7's SPIR-V code "
            f"generator has no f64 tanh, exp, log or pow): use f32, or arch 'cpu' or 'cuda' "
            f"for f64")


def check_names(arch: str = "cpu", precision: str = "f64") -> None:
    """Refuse an unknown arch or precision name, or a precision the arch cannot run (without
    starting Taichi).

    Raises:
        ValueError: naming the allowed values; PrecisionUnsupportedError (a ValueError): f64
            on a SPIR-V arch.
    """
    if precision not in PRECISION_NAMES:
        raise ValueError(f"precision must be one of {sorted(PRECISION_NAMES)}, got {precision!r}")
    if arch not in ARCH_NAMES:
        raise ValueError(f"arch must be one of {sorted(ARCH_NAMES)}, got {arch!r}")
    _check_precision(arch, precision)


def resolved_arch(arch: str) -> str:
    """The arch that runs `arch`: itself, or for "gpu" the one Taichi picked (once started)."""
    if arch == "gpu" and _current is not None and _current[0] == "gpu":
        import taichi as ti
        return ti.lang.impl.current_cfg().arch.name
    return arch


def env_steps_per_kernel(arch: str) -> int | None:
    """Most env steps one kernel launch of the forward simulator may run on `arch`: 1 on SPIR-V
    archs (`SPIRV_ENV_STEPS_PER_KERNEL`), None elsewhere (no limit: a whole
    `Simulator.step` call, up to `voxtaichi.physics.cache.STEPS_PER_CALL` env steps in the
    drivers, runs in one launch)."""
    return SPIRV_ENV_STEPS_PER_KERNEL if resolved_arch(arch) in SPIRV_ARCHS else None


def real_type(precision: str):
    """The Taichi float type of a precision name ("f64" or "f32")."""
    import taichi as ti

    check_names(precision=precision)
    return ti.f64 if precision == "f64" else ti.f32


def ndarray(dtype, shape):
    """A Taichi ndarray of the current program (every simulator array is one of these).

    Taichi's ndarray finaliser deletes through whichever program is current when it runs, so
    an ndarray collected after a re-initialisation can free a newer program's ndarray that
    reuses its address. `ensure` therefore detaches the ndarrays still referenced when it
    re-initialises (their memory goes with their program), and their finalisers do nothing.
    """
    import taichi as ti

    out = ti.ndarray(dtype, shape)
    _live_ndarrays.add(out)
    return out


def _detach_ndarrays():
    for array in list(_live_ndarrays):
        array.arr = None          # Taichi's finaliser then deletes nothing
    _live_ndarrays.clear()


def ensure(arch: str = "cpu", precision: str = "f64", debug: bool = False) -> int:
    """Initialise Taichi for (arch, precision) unless it already is; returns the generation.

    Raises:
        ValueError: unknown arch or precision name, or an arch this machine lacks;
            PrecisionUnsupportedError (a ValueError): f64 on a SPIR-V arch.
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
        _detach_ndarrays()
        ti.init(**kwargs)
        generation += 1           # earlier simulators' fields are gone, whatever follows
        actual = ti.lang.impl.current_cfg().arch
        if arch != "gpu" and actual != ti_arch:
            _current = None
            raise ValueError(f"arch {arch!r} is not available on this machine (Taichi would "
                             f"fall back to {actual.name}); use arch='cpu'")
        if arch == "gpu" and precision not in supported_precisions(actual.name):
            _current = None
            _check_precision(actual.name, precision, named=arch)
        _current = wanted
    return generation
