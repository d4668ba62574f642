"""Where sweep work runs: in this process, or as Ray tasks whose results return to the driver.

An executor maps a picklable function over argument tuples and yields ``(index, result)``
as results arrive (in any order); only the caller writes files. A task's result depends only
on its arguments, so a Ray task lost with its node (a killed raylet, a crashed worker) is run
again elsewhere, and the run's records are those of a run without the failure.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Callable, Iterator, Sequence

from evo.progress import default_log
from evo.ray_loopback import LOOPBACK_HEAD, LOOPBACK_IP, is_loopback_address, loopback_only
from voxtaichi import runtime


class RayAddressError(ValueError):
    """No Ray cluster to join at the address given (or none on loopback at a loopback address)."""


class LocalExecutor:
    """Runs tasks one after another in this process."""

    name = "local"

    def n_slots(self) -> int:
        """Tasks that run at once: 1."""
        return 1

    def map_unordered(self, fn: Callable, tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """Yields (index, fn(*tasks[index])) in task order."""
        for index, args in enumerate(tasks):
            yield index, fn(*args)

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _driver_pythonpath() -> str:
    """The driver's own import roots (not the interpreter's), for workers of a local Ray."""
    prefixes = {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)}
    roots = []
    for entry in [os.getcwd(), *sys.path]:
        path = os.path.realpath(entry or os.getcwd())
        if os.path.isdir(path) and not any(path.startswith(p + os.sep) or path == p for p in prefixes):
            if path not in roots:
                roots.append(path)
    extra = os.environ.get("PYTHONPATH")
    return os.pathsep.join(roots + ([extra] if extra else []))


class RayExecutor:
    """Runs tasks as Ray tasks on a local Ray instance or an existing cluster.

    Args:
        address: cluster address (e.g. "HEAD:6379", "ray://host:10001" or "auto"); None takes
            ``RAY_ADDRESS`` if it is set (Ray's convention), else starts a local instance with ``num_cpus`` CPUs whose workers see this process's import
            path. The local instance, and a driver joining a cluster at a loopback address,
            run on 127.0.0.1 only (``evo.ray_loopback``).
        num_cpus: CPUs of the local instance (default: all).
        cpus_per_task: CPUs each task reserves.
        gpus_per_task: GPUs each task reserves (e.g. 1 with arch="cuda").
        runtime_env: Ray runtime environment for the job (e.g. {"py_modules": [...]} on a
            cluster whose nodes lack this code).
        max_in_flight: most tasks submitted at once (default: twice the task slots).
        max_attempts: runs of a task lost with its node or worker before the run fails.
        log: receives one line per lost task and what is done about it (default: stderr).
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None,
                 cpus_per_task: float = 1, gpus_per_task: float = 0,
                 runtime_env: dict | None = None, max_in_flight: int | None = None,
                 max_attempts: int = 3, log: Callable[[str], None] | None = None):
        # Ray's convention: a driver without an address joins the cluster in RAY_ADDRESS
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.num_cpus = num_cpus
        self.cpus_per_task, self.gpus_per_task = cpus_per_task, gpus_per_task
        self.runtime_env, self.max_in_flight = runtime_env, max_in_flight
        self.max_attempts, self.log = max_attempts, log or default_log
        self.redone = 0  # tasks run again after a loss
        self._started = False

    def _ensure_ray(self):
        import ray

        if not ray.is_initialized():
            runtime_env = dict(self.runtime_env or {})
            env_vars = runtime_env["env_vars"] = dict(runtime_env.get("env_vars", {}))
            # a task's simulator uses the CPUs the task reserves, not every core of its node
            env_vars.setdefault(runtime.THREADS_ENV, str(max(1, round(self.cpus_per_task))))
            if self.address is None:
                env_vars.setdefault("PYTHONPATH", _driver_pythonpath())
                with loopback_only():  # "local": a new instance, never one found on the machine
                    ray.init(address="local", num_cpus=self.num_cpus, include_dashboard=False,
                             runtime_env=runtime_env, log_to_driver=True,
                             _node_ip_address=LOOPBACK_IP)
            elif is_loopback_address(self.address):
                with loopback_only():  # a cluster on this machine: joined on loopback too
                    try:
                        ray.init(address=self.address, runtime_env=runtime_env,
                                 _node_ip_address=LOOPBACK_IP)
                    except (ConnectionError, RuntimeError) as err:
                        raise RayAddressError(
                            f"no Ray node on loopback at {self.address} ({type(err).__name__}): a "
                            "head on this machine must run on 127.0.0.1, started with "
                            f"`{LOOPBACK_HEAD}` (docs/cluster.md); to join a cluster of other "
                            "machines, give its head's network address") from None
            else:
                try:
                    ray.init(address=self.address, runtime_env=runtime_env)
                except ConnectionError as err:
                    raise RayAddressError(f"cannot reach a Ray cluster at {self.address}: "
                                          f"{str(err).splitlines()[0]}") from None
            self._started = True
        return ray

    def map_unordered(self, fn: Callable, tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """Submits tasks (at most max_in_flight at a time) and yields (index, result) as each ends.

        A task lost with its node or worker is submitted again (up to ``max_attempts`` runs),
        with one line saying so; an error the task itself raised is not retried.

        Raises:
            Whatever a task raised (as a Ray task error) once its result is fetched, or the
            loss of a task that ran ``max_attempts`` times.
        """
        ray = self._ensure_ray()
        lost = _node_failures()
        remote = ray.remote(num_cpus=self.cpus_per_task, num_gpus=self.gpus_per_task,
                            max_retries=0)(fn)  # retried here, where the loss can be reported
        limit = self.max_in_flight
        if limit is None:
            limit = 2 * self.n_slots()
        pending: dict = {}
        runs: dict[int, int] = {}
        next_task = 0
        while next_task < len(tasks) or pending:
            while next_task < len(tasks) and len(pending) < limit:
                pending[remote.remote(*tasks[next_task])] = next_task
                runs[next_task] = 1
                next_task += 1
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                index = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except lost as err:
                    if runs[index] >= self.max_attempts:
                        raise
                    runs[index] += 1
                    self.redone += 1
                    self.log(f"ray: task {index} was lost with its node or worker "
                             f"({type(err).__name__}); running it again, attempt {runs[index]} of "
                             f"{self.max_attempts} (same result: a task depends on its inputs only)")
                    pending[remote.remote(*tasks[index])] = index
                    continue
                yield index, result

    def n_slots(self) -> int:
        """Tasks the cluster runs at once (its CPUs, or GPUs, over what one task reserves)."""
        ray = self._ensure_ray()
        slots = ray.cluster_resources().get("CPU", 1) / max(self.cpus_per_task, 1e-9)
        if self.gpus_per_task:
            slots = min(slots, ray.cluster_resources().get("GPU", 0) / self.gpus_per_task)
        return max(1, int(slots))

    def close(self) -> None:
        """Shuts Ray down if this executor started it."""
        if self._started:
            import ray

            ray.shutdown()
            self._started = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _node_failures() -> tuple[type[BaseException], ...]:
    """Ray's errors for a task lost with its worker or node (not raised by the task itself)."""
    import ray.exceptions as errors

    names = ("WorkerCrashedError", "NodeDiedError", "ObjectLostError", "LocalRayletDiedError")
    return tuple(getattr(errors, n) for n in names if hasattr(errors, n))


def make_executor(executor="local", address: str | None = None, num_cpus: int | None = None,
                  log: Callable[[str], None] | None = None, **ray_options):
    """An executor from a name ("local" or "ray") or an executor instance (returned as is).

    Raises:
        ValueError: on an unknown name.
    """
    if not isinstance(executor, str):
        return executor
    if executor == "local":
        return LocalExecutor()
    if executor == "ray":
        return RayExecutor(address=address, num_cpus=num_cpus, log=log, **ray_options)
    raise ValueError(f"executor must be 'local' or 'ray', got {executor!r}")
