"""`contractflight up`: starts a stack (with its CPU affinity), restarts a killed service,
stops everything on SIGTERM."""
from __future__ import annotations

import os
import signal
import time

from schemas.codec import codec_for
from schemas.messages import Health
from schemas.stack import ZenohConfig
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.selfcheck import VEHICLE
from services.runtime.session import open_session
from tests.procs import free_port, spawn, stop


def test_launcher_restarts_a_killed_service_and_stops_all(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    stack = tmp_path / "stack.toml"
    stack.write_text(f'''
vehicle = "{VEHICLE}"
[zenoh]
connect = ["{ep}"]
[[services]]
name = "router"
command = "router"
args = ["--listen", "{ep}"]
[[services]]
name = "selfcheck-pong"
command = "selfcheck"
args = ["--role", "pong", "--connect", "{ep}"]
restart = true
cpus = [0]
''')
    launcher = spawn("up", "--stack", str(stack), "--grace", "2")
    try:
        time.sleep(1.0)
        with open_session(ZenohConfig(connect=[ep])) as session:
            watcher = LivelinessWatcher(session, VEHICLE)
            health: list[Health] = []
            session.declare_subscriber(f"cf/{VEHICLE}/health/selfcheck-pong",
                                       lambda s: health.append(codec_for(Health).decode(s.payload.to_bytes())))
            assert watcher.wait_for("selfcheck-pong", True, 30)
            deadline = time.monotonic() + 5
            while not health and time.monotonic() < deadline:
                time.sleep(0.1)
            first_pid = health[-1].pid
            assert os.sched_getaffinity(first_pid) == {0}  # the stack's cpus = [0]
            os.kill(first_pid, signal.SIGKILL)
            assert watcher.wait_for("selfcheck-pong", False, 15)
            assert watcher.wait_for("selfcheck-pong", True, 30), "not restarted"
            deadline = time.monotonic() + 5
            while health[-1].pid == first_pid and time.monotonic() < deadline:
                time.sleep(0.1)
            assert health[-1].pid != first_pid
    finally:
        rc, took = stop(launcher, timeout_s=10)
    assert rc == 0, f"exit code {rc} after {took:.1f} s"
