"""Helpers for tests that run real `contractflight` processes on loopback."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def spawn(*args: str, env: dict | None = None, stdout=subprocess.PIPE) -> subprocess.Popen:
    """Start `contractflight ARGS...` with this interpreter; stderr is merged into stdout."""
    e = dict(os.environ, CF_LOG="INFO", PYTHONUNBUFFERED="1")
    e.update(env or {})
    return subprocess.Popen([sys.executable, "-m", "services.runtime.cli", *args], env=e,
                            stdout=stdout, stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> tuple[int, float]:
    """SIGTERM, then wait; returns (exit code, seconds it took). Kills it if it hangs."""
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        rc = proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    return rc, time.monotonic() - t0


@contextmanager
def running(*args: str, env: dict | None = None):
    proc = spawn(*args, env=env)
    try:
        yield proc
    finally:
        stop(proc)
