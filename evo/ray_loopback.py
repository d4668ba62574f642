"""Ray on this machine only: every Ray instance the project starts or joins here stays on 127.0.0.1.

Anyone who can reach a Ray cluster's ports can run code on it. Ray binds its servers (GCS,
raylets, workers, agents) to loopback only when the node's IP address is 127.0.0.1, but it
rewrites "127.0.0.1" and "localhost", wherever a user gives them (``ray.init``'s node address
and cluster address, ``ray start --node-ip-address``), to the machine's network address so that
other machines could join. It does not when multi-node clusters are switched off
(``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, Ray's own switch, read from the environment by Ray's
processes and from ``ray_constants`` by this one). ``loopback_only()`` switches them off while the
project's local instance runs, and for a driver joining a cluster whose address is a loopback one;
a cluster at any other address is left exactly as Ray handles it.

Ray's dashboard process also asks the cloud metadata services which cloud it runs on
(169.254.169.254 and metadata.google.internal, over HTTP) each time a head starts, whether usage
stats are on or off (ray 2.61, ``UsageStatsHead.run``). Its requests honour the proxy variables,
so ``loopback_only()`` points them at a closed loopback port, where they fail at once; Ray's own
connections, all to loopback addresses, bypass that proxy (``no_proxy``).
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
from typing import Iterator

LOOPBACK_IP = "127.0.0.1"
CLUSTERS_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"  # Ray's switch for multi-node clusters
CLOSED_PROXY = f"http://{LOOPBACK_IP}:9"           # the discard port: nothing listens there
# HTTP to anything but loopback sent to the closed proxy (the variables in both cases, as
# programs read one or the other)
PROXY_ENV = {**{name: CLOSED_PROXY for name in ("http_proxy", "https_proxy")},
             "no_proxy": f"{LOOPBACK_IP},localhost,::1"}
PROXY_ENV |= {name.upper(): value for name, value in PROXY_ENV.items()}
# what Ray's processes see inside `loopback_only()`: no multi-node clusters, and the closed proxy
LOOPBACK_ENV = {CLUSTERS_ENV: "0", **PROXY_ENV}
# a head of a cluster of this machine alone, every server on loopback (docs/cluster.md)
LOOPBACK_HEAD = (f"{CLUSTERS_ENV}=0 " + " ".join(f"{k}={v}" for k, v in PROXY_ENV.items() if k.islower())
                 + f" ray start --head --node-ip-address {LOOPBACK_IP} --include-dashboard=false --port PORT")


def is_loopback_address(address: str | None) -> bool:
    """Whether a Ray cluster address ("host:port", "localhost:port") names this machine's loopback.

    Ray client addresses ("ray://...") and "auto" are not: they are passed to Ray as given.
    """
    if not address or "://" in address or address == "auto":
        return False
    host = address.rpartition(":")[0] or address
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def is_loopback_ip(ip: str) -> bool:
    """Whether an IP address (as psutil or ``ss`` print it, IPv4-mapped included) is a loopback one."""
    parsed = ipaddress.ip_address(ip.split("%", 1)[0])
    mapped = getattr(parsed, "ipv4_mapped", None)
    return (mapped or parsed).is_loopback


@contextlib.contextmanager
def loopback_only() -> Iterator[None]:
    """Ray started or joined inside this block runs on 127.0.0.1: this process, and the processes
    it starts, see multi-node clusters switched off and `LOOPBACK_ENV`'s proxy; both are restored
    on leaving."""
    from ray._private import ray_constants

    before_env = {name: os.environ.get(name) for name in LOOPBACK_ENV}
    before_flag = ray_constants.ENABLE_RAY_CLUSTER
    os.environ.update(LOOPBACK_ENV)
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = before_flag
        for name, value in before_env.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
