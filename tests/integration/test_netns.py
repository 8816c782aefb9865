"""Multi-host behaviour with Linux network namespaces (what containers are made of): a
router on "host A", a node on "host B" reaching it over a veth link, and tools on A that
see B's node (liveliness + Health) through the router (both join as clients: their router
is on another host); and a host with loopback only, where the router topology carries
data. Skipped without root / iproute2."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid

import pytest

pytestmark = [pytest.mark.netns, pytest.mark.slow]  # processes in network namespaces, in real time

NEEDS = os.geteuid() == 0 and shutil.which("ip") is not None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def _add_namespaces(*names: str) -> None:
    """Create the namespaces (loopback up in each), or skip the test where that is not allowed."""
    if not NEEDS:
        pytest.skip("needs root and iproute2 (ip netns)")
    try:
        for ns in names:
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
    except subprocess.CalledProcessError as e:
        _del_namespaces(*names)
        pytest.skip(f"cannot create network namespaces here: {e.stderr.decode().strip()}")


def _del_namespaces(*names: str) -> None:
    for ns in names:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


@pytest.fixture
def two_hosts():
    tag = uuid.uuid4().hex[:6]
    a, b = f"cfa{tag}", f"cfb{tag}"
    subnet = f"10.251.{int(tag[:2], 16)}"
    _add_namespaces(a, b)
    try:
        _ip("link", "add", f"va{tag}", "type", "veth", "peer", "name", f"vb{tag}")
        _ip("link", "set", f"va{tag}", "netns", a)
        _ip("link", "set", f"vb{tag}", "netns", b)
        for ns, dev, addr in ((a, f"va{tag}", f"{subnet}.1/24"), (b, f"vb{tag}", f"{subnet}.2/24")):
            _ip("-n", ns, "addr", "add", addr, "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
        yield a, b, f"{subnet}.1"
    finally:
        _del_namespaces(a, b)


def _in_ns(ns: str, *args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, CF_LOG="INFO", PYTHONUNBUFFERED="1")
    return subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "services.runtime.cli", *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def test_a_node_on_another_host_is_seen_through_the_router(two_hosts):
    a, b, router_ip = two_hosts
    ep = f"tcp/{router_ip}:7447"
    router = _in_ns(a, "router", "--listen", ep, "--vehicle", "selfcheck")
    pong = None
    try:
        pong = _in_ns(b, "selfcheck", "--role", "pong", "--connect", ep)
        status = subprocess.run(
            ["ip", "netns", "exec", a, sys.executable, "-m", "services.runtime.cli", "status", "--once",
             "--wait", "6", "--vehicle", "selfcheck", "--connect", ep],
            capture_output=True, text=True, timeout=60)
        rows = [row for row in status.stdout.splitlines() if row.startswith("selfcheck-pong")]
        assert rows, status.stdout + status.stderr
        assert " yes " in rows[0] and "running" in rows[0]
    finally:
        for p in (pong, router):
            if p is not None:
                p.terminate()
                p.wait(10)


@pytest.fixture
def loopback_only_host():
    """A network namespace with nothing but loopback (a host with no network up)."""
    ns = f"cflo{uuid.uuid4().hex[:6]}"
    _add_namespaces(ns)
    try:
        yield ns
    finally:
        _del_namespaces(ns)


def test_the_router_topology_carries_data_on_a_host_with_loopback_only(loopback_only_host):
    """Peers listening on Zenoh's default tcp/[::]:0 advertised no locator there (loopback is
    left out), so the peers that met through the router never connected: the pong never
    came up. They listen on loopback now (services/runtime/session.py)."""
    r = subprocess.run(["ip", "netns", "exec", loopback_only_host, sys.executable, "-m", "services.runtime.cli",
                        "selfcheck", "--via", "router", "--pings", "50", "--frames", "30"],
                       capture_output=True, text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert "(50 pings, 0 lost)" in out and "frames: 30/30 received" in out, out
