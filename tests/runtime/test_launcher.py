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


def _refused(tmp_path, monkeypatch, caplog, body: str) -> str:
    """`up` on a stack with ``body``: exit 2 before any process starts; the logged error."""
    import services.runtime.launcher as launcher

    def never(child) -> None:
        raise AssertionError(f"{child.spec.name} was started")

    monkeypatch.setattr(launcher.Child, "start", never)
    path = tmp_path / "stack.toml"
    path.write_text(f'vehicle = "{VEHICLE}"\n' + body)
    with caplog.at_level("ERROR"):
        assert launcher.main(["--stack", str(path)]) == 2
    return caplog.text


def _service(name: str, command: str, **fields: str) -> str:
    return f'[[services]]\nname = "{name}"\ncommand = "{command}"\n' + "".join(
        f"{k} = {v}\n" for k, v in fields.items())


def test_a_bad_stack_is_refused_naming_file_service_field_and_value(tmp_path, monkeypatch, caplog):
    router = _service("router", "router", args='["--listen", "tcp/127.0.0.1:7"]')
    cases = {
        _service("x", "fly"): "service 'x': command = 'fly': unknown command",
        _service("fusion", "fusion", config='"nope.toml"'): "service 'fusion': config = 'nope.toml': no such file",
        _service("fusion", "fusion") * 2: "service 'fusion': name = 'fusion': duplicate service name",
        _service("fusion", "fusion", cpus="[4096]"): "service 'fusion': cpus = [4096]: CPU [4096] not available",
        _service("mpc", "mpc", args='["run", "--bogus"]'): "service 'mpc': args = ['--bogus']: unrecognized",
        _service("r2", "router", config='"gone.toml"'): "service 'r2': config = 'gone.toml': no such file",
    }
    for body, message in cases.items():
        caplog.clear()
        text = _refused(tmp_path, monkeypatch, caplog, router + body)
        assert str(tmp_path / "stack.toml") in text and message in text, text


def test_a_lockstep_stack_is_not_started_as_processes(tmp_path, monkeypatch, caplog):
    assert "runs every node in one process" in _refused(tmp_path, monkeypatch, caplog, 'clock = "lockstep"\n')


def test_a_service_that_cannot_start_stops_the_ones_already_started(tmp_path):
    """The second service fails to start: the first (a real process) is stopped, exit 1."""
    import sys

    from schemas.stack import load_stack
    from services.runtime import launcher

    path = tmp_path / "stack.toml"
    path.write_text(f'vehicle = "{VEHICLE}"\n' + _service("first", "selfcheck") + _service("second", "selfcheck"))
    up = launcher.Launcher(load_stack(path), path, grace_s=5.0)
    first, second = up.children
    first.argv = [sys.executable, "-c", "import time; time.sleep(600)"]
    second.argv = [str(tmp_path / "no-such-program")]
    assert up.run() == 1
    assert first.proc is not None and first.proc.poll() is not None   # stopped, and reaped
    assert second.proc is None


def test_a_child_that_ignores_sigterm_is_killed_after_the_grace_time(tmp_path):
    import subprocess
    import sys

    from schemas.stack import load_stack
    from services.runtime import launcher

    path = tmp_path / "stack.toml"
    path.write_text(f'vehicle = "{VEHICLE}"\n' + _service("stubborn", "selfcheck"))
    up = launcher.Launcher(load_stack(path), path, grace_s=0.5)
    child = up.children[0]
    child.argv = [sys.executable, "-c", "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                  "print('ready', flush=True); time.sleep(600)"]
    child.proc = subprocess.Popen(child.argv, stdout=subprocess.PIPE, text=True)
    assert child.proc.stdout is not None and child.proc.stdout.readline() == "ready\n"
    up.shutdown()
    assert child.proc.returncode == -signal.SIGKILL
