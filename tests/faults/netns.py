"""Another host for the probes: a network namespace joined to this one by a veth pair (only
our own addresses: 10.253.X.1 here, 10.253.X.2 there). Needs root and iproute2."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import uuid
from contextlib import contextmanager

import pytest

from tests.faults.flight import children

NEEDS = os.geteuid() == 0 and shutil.which("ip") is not None and shutil.which("ss") is not None


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@contextmanager
def other_host():
    """(namespace name, this host's address as the namespace sees it)."""
    if not NEEDS:
        pytest.skip("needs root, iproute2 and ss")
    tag = uuid.uuid4().hex[:6]
    ns, here, there = f"cfx{tag}", f"fxa{tag}", f"fxb{tag}"
    subnet = f"10.253.{int(tag[:2], 16)}"
    try:
        _ip("netns", "add", ns)
    except subprocess.CalledProcessError as e:
        pytest.skip(f"cannot create a network namespace: {e.stderr.decode().strip()}")
    try:
        _ip("link", "add", here, "type", "veth", "peer", "name", there)
        _ip("link", "set", there, "netns", ns)
        _ip("addr", "add", f"{subnet}.1/24", "dev", here)
        _ip("link", "set", here, "up")
        _ip("-n", ns, "addr", "add", f"{subnet}.2/24", "dev", there)
        _ip("-n", ns, "link", "set", there, "up")
        _ip("-n", ns, "link", "set", "lo", "up")
        yield ns, f"{subnet}.1"
    finally:
        subprocess.run(["ip", "link", "del", here], capture_output=True, timeout=10)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def run_in(ns: str, code: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    """Python code run in the namespace with this interpreter (the repository on its path)."""
    return subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", code], capture_output=True,
                          text=True, timeout=timeout_s, cwd=os.getcwd())


def cli_in(ns: str, *args: str, timeout_s: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-m", "services.runtime.cli", *args],
                          capture_output=True, text=True, timeout=timeout_s)


def listening_sockets(root_pid: int) -> list[tuple[str, str, int]]:
    """(proto, address, port) of every socket a process tree listens on (TCP listen, UDP bound)."""
    pids = {root_pid}
    todo = [root_pid]
    while todo:
        for c in children(todo.pop()):
            if c not in pids:
                pids.add(c)
                todo.append(c)
    out = subprocess.run(["ss", "-Hlnptu"], capture_output=True, text=True, timeout=10).stdout
    found = []
    for line in out.splitlines():
        owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
        if not owners & pids:
            continue
        cols = line.split()
        addr, _, port = cols[4].rpartition(":")
        found.append((cols[0], addr.strip("[]"), int(port)))
    return found
