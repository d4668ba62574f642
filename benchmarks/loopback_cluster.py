"""A real multi-node Ray cluster on this machine, every node on 127.0.0.1 and nothing else.

``ray start`` cannot start such a cluster: it rewrites a worker node's "127.0.0.1" to the
machine's network address, and refuses worker nodes once multi-node clusters are switched off
(``evo.ray_loopback``). Ray's own multi-node test cluster (``ray.cluster_utils.Cluster``) takes
the node address as given, so a host process holds one: a head without CPUs and worker nodes of
one CPU each, each a raylet of its own with its own workers. Drivers join it with
``--executor ray --address`` and attach to the head's raylet (Ray prefers the head among nodes of
one address).

    python -m benchmarks.loopback_cluster [--workers 2]

starts one and prints its address, then lists every TCP socket of its processes each time a line
is entered (until end of input). ``LoopbackCluster`` drives it from Python (tests, benchmarks).
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _host(workers: int) -> None:
    """The host process: starts the cluster, answers "add" with a new worker node, ends at EOF."""
    from ray.cluster_utils import Cluster

    from evo.ray_loopback import LOOPBACK_IP, PROXY_ENV

    os.environ.update(PROXY_ENV)             # the head's dashboard asks no cloud metadata service
    cluster = Cluster(shutdown_at_exit=True)
    cluster.add_node(num_cpus=0, node_ip_address=LOOPBACK_IP, include_dashboard=False)
    for _ in range(workers):
        cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK_IP)
    print(f"address {cluster.address}", flush=True)
    for line in sys.stdin:
        if line.strip() == "add":
            cluster.add_node(num_cpus=1, node_ip_address=LOOPBACK_IP)
            print("added", flush=True)
    cluster.shutdown()


def short_ray_dir() -> Path:
    """A new session directory of its own under /tmp: Ray's socket paths must fit in 107
    characters, which a test's tmp_path may not leave room for."""
    return Path(tempfile.mkdtemp(prefix="ray-", dir="/tmp"))


class LoopbackCluster:
    """A loopback multi-node cluster in a host process of its own, and what is done to it."""

    def __init__(self):
        self.ray_dir = short_ray_dir()
        self.env = {**os.environ, "RAY_TMPDIR": str(self.ray_dir), "PYTHONPATH": str(ROOT),
                    "RAY_USAGE_STATS_ENABLED": "0"}
        self.address: str | None = None
        self.host: subprocess.Popen | None = None

    def start(self, workers: int = 2) -> None:
        self.host = subprocess.Popen([sys.executable, "-m", "benchmarks.loopback_cluster", "--host",
                                      "--workers", str(workers)], cwd=ROOT, env=self.env, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self.address = self._answer("address ").split()[1]

    def _answer(self, starts: str) -> str:
        for line in self.host.stdout:
            if line.startswith(starts):
                return line.strip()
        raise RuntimeError(f"the cluster's host process ended (rc {self.host.wait()}) before "
                           f"saying {starts.strip()!r}")

    def add_worker(self) -> None:
        self.host.stdin.write("add\n")
        self.host.stdin.flush()
        self._answer("added")

    def raylets(self) -> list[int]:
        """PIDs of the worker nodes' raylets (the head's has no CPU; it is left alone)."""
        out = subprocess.run(["pgrep", "-f", "raylet/raylet"], capture_output=True, text=True).stdout
        pids = []
        for pid in map(int, out.split()):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if str(self.ray_dir) in cmd and "node:__internal_head__" not in cmd:
                pids.append(pid)
        return pids

    def kill_worker_node(self) -> int:
        """SIGKILLs one worker node: its raylet and every process under it."""
        import psutil

        raylet = psutil.Process(self.raylets()[0])
        for process in [*raylet.children(recursive=True), raylet]:
            try:
                process.send_signal(signal.SIGKILL)
            except psutil.NoSuchProcess:
                pass
        return raylet.pid

    def stop(self) -> None:
        if self.host is not None and self.host.poll() is None:
            self.host.stdin.close()
            try:
                self.host.wait(timeout=120)
            except subprocess.TimeoutExpired:
                self.host.kill()
        shutil.rmtree(self.ray_dir, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def tcp_sockets(pids) -> set[tuple]:
    """Every TCP socket of the given processes and all their descendants, as
    (process name, status, local address, peer address or None)."""
    import psutil

    processes = []
    for pid in pids:
        try:
            root = psutil.Process(pid)
            processes += [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            continue
    found = set()
    for process in processes:
        try:
            name = process.name()
            connections = process.net_connections(kind="tcp")
        except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
            continue
        for c in connections:
            found.add((name, c.status, (c.laddr.ip, c.laddr.port),
                       (c.raddr.ip, c.raddr.port) if c.raddr else None))
    return found


def off_loopback(sockets) -> list[tuple]:
    """The sockets whose local or peer address is not a loopback one (a wildcard one included)."""
    from evo.ray_loopback import is_loopback_ip

    return sorted(s for s in sockets
                  if not is_loopback_ip(s[2][0]) or (s[3] is not None and not is_loopback_ip(s[3][0])))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="worker nodes (1 CPU each)")
    parser.add_argument("--host", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.host:
        _host(args.workers)
        return 0
    with LoopbackCluster() as cluster:
        cluster.start(args.workers)
        print(f"cluster at {cluster.address} (head + {args.workers} worker nodes); "
              "enter a line to list its TCP sockets, end of input to stop", flush=True)
        for _ in sys.stdin:
            sockets = tcp_sockets([cluster.host.pid])
            for s in sorted(sockets):
                print(*s)
            print(f"{len(sockets)} sockets, {len(off_loopback(sockets))} off loopback", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
