"""`contractflight up` as a supervisor, with real processes on loopback: the router is
restarted by default (no ``restart`` in its entry) and shows in `status` like a service;
an operator command sent right after the router was killed (kill -9) is answered, on the
SITL bus and on the companion bus (mutual TLS clients); an unauthenticated stack says so
in one WARNING line."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from schemas.codec import codec_for
from schemas.messages import Health
from schemas.stack import ZenohConfig
from services.runtime.keys_cmd import common_name, make_keys
from services.runtime.selfcheck import VEHICLE
from services.runtime.session import SessionConfigError, open_session
from tests.procs import free_port, spawn, stop

DEPLOY_ZENOH = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
PONG = "selfcheck-pong"


def _router_config(tmp_path: Path) -> Path:
    """deploy/zenoh/router-tls.json5 with the pong's certificate name among the services (what
    an operator adds for a new service)."""
    conf = json.loads(str(zenoh.Config.from_file(str(DEPLOY_ZENOH / "router-tls.json5"))))
    subject = next(s for s in conf["access_control"]["subjects"] if s["id"] == "services")
    subject["cert_common_names"].append(common_name(PONG))
    out = tmp_path / "router-tls.json5"
    out.write_text(json.dumps(conf))
    return out


def _stack(tmp_path: Path, tls: bool) -> tuple[Path, ZenohConfig]:
    """A router (no restart key: the default) and the pong node; tcp peers, or TLS clients."""
    port = free_port()
    if tls:
        keys = tmp_path / "keys"
        make_keys(keys, [PONG], [], days=2)
        ep = f"tls/127.0.0.1:{port}"
        zenoh = f'mode = "client"\nconnect = ["{ep}"]\ntls_dir = "{keys}"\nshm = false\n'
        router_args = f'["--config-file", "{_router_config(tmp_path)}", "--listen", "{ep}"]'
        zcfg = ZenohConfig(mode="client", connect=[ep], tls_dir=str(keys), shm=False)
    else:
        ep = f"tcp/127.0.0.1:{port}"
        zenoh = f'connect = ["{ep}"]\n'
        router_args = f'["--listen", "{ep}"]'
        zcfg = ZenohConfig(connect=[ep])
    stack = tmp_path / "stack.toml"
    stack.write_text(f'vehicle = "{VEHICLE}"\n[zenoh]\n{zenoh}\n'
                     f'[[services]]\nname = "router"\ncommand = "router"\nargs = {router_args}\n\n'
                     f'[[services]]\nname = "{PONG}"\ncommand = "selfcheck"\nargs = ["--role", "pong"]\n')
    return stack, zcfg


def _open_when_up(zcfg: ZenohConfig, timeout_s: float = 30.0):
    """A session once the router accepts it (a TLS client cannot open without it)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return open_session(zcfg)
        except SessionConfigError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _cmd(stack: Path, verb: str, timeout_s: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.runtime.cli", "cmd", PONG, verb,
                           "--stack", str(stack), "--timeout", str(timeout_s)],
                          capture_output=True, text=True, timeout=timeout_s + 30)


def _collect(proc: subprocess.Popen, lines: list[str]) -> threading.Thread:
    out = proc.stdout
    assert out is not None                          # started with stdout=PIPE
    t = threading.Thread(target=lambda: lines.extend(out), daemon=True)
    t.start()
    return t


@pytest.mark.parametrize("tls", [False, True], ids=["sitl-peers", "companion-tls-clients"])
def test_router_is_restarted_by_default_shown_in_status_and_commands_go_through(tmp_path, tls):
    stack, zcfg = _stack(tmp_path, tls)
    launcher = spawn("up", "--stack", str(stack), "--grace", "2")
    lines: list[str] = []
    reader = _collect(launcher, lines)
    try:
        routers: list[Health] = []
        with _open_when_up(zcfg) as session:        # the read-only identity (gcs)
            session.declare_subscriber(f"cf/{VEHICLE}/health/router",
                                       lambda s: routers.append(codec_for(Health).decode(s.payload.to_bytes())))
            first = _cmd(stack, "ping")
            assert first.returncode == 0 and "ok" in first.stdout, first.stdout + first.stderr
            status = subprocess.run([sys.executable, "-m", "services.runtime.cli", "status", "--once",
                                     "--wait", "3", "--stack", str(stack)], capture_output=True, text=True,
                                    timeout=60)
            row = [r for r in status.stdout.splitlines() if r.startswith("router ")]
            assert row and " yes " in row[0] and "running" in row[0], status.stdout + status.stderr
            deadline = time.monotonic() + 10
            while not routers and time.monotonic() < deadline:
                time.sleep(0.1)
            router_pid = routers[-1].pid
        os.kill(router_pid, signal.SIGKILL)
        after = _cmd(stack, "ping")                 # sent while the router is down / restarting
        assert after.returncode == 0 and "ok" in after.stdout, after.stdout + after.stderr
    finally:
        rc, _ = stop(launcher, timeout_s=15)
        reader.join(5)
    text = "".join(lines)
    assert "router exited with code -9; restarting in 0.5 s" in text, text
    assert rc == 0, text
    warnings = [line for line in lines if "NOT authenticated" in line]
    assert len(warnings) == (0 if tls else 1), warnings


def test_a_service_refusing_its_input_is_not_restarted_and_says_why(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    stack = tmp_path / "stack.toml"
    stack.write_text(f'vehicle = "{VEHICLE}"\n[zenoh]\nconnect = ["{ep}"]\n'
                     f'[[services]]\nname = "router"\ncommand = "router"\nargs = ["--listen", "{ep}"]\n\n'
                     '[[services]]\nname = "sim"\ncommand = "sim"\nargs = ["--speed", "-5", "--no-camera"]\n'
                     'restart = true\n')
    launcher = spawn("up", "--stack", str(stack), "--grace", "2")
    lines: list[str] = []
    reader = _collect(launcher, lines)
    try:
        deadline = time.monotonic() + 60
        while not any("not restarted" in line for line in lines) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)          # longer than the first back-off (0.5 s): no second start
    finally:
        stop(launcher, timeout_s=15)
        reader.join(5)
    text = "".join(lines)
    assert "sim cannot start: sim command line: speed = -5.0" in text, text
    assert "sim exited with code 2 (its configuration or command line): not restarted" in text, text
    assert sum("starting sim:" in line for line in lines) == 1, text
    assert "Traceback" not in text


def test_the_bridge_is_restarted_by_default(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    bridge_toml = Path(__file__).resolve().parents[2] / "deploy" / "bridge.toml"
    stack = tmp_path / "stack.toml"
    stack.write_text(f'vehicle = "{VEHICLE}"\n[zenoh]\nconnect = ["{ep}"]\n'
                     f'[[services]]\nname = "router"\ncommand = "router"\nargs = ["--listen", "{ep}"]\n\n'
                     f'[[services]]\nname = "bridge"\ncommand = "bridge"\nconfig = "{bridge_toml}"\n'
                     f'args = ["--url", "udpin:127.0.0.1:{free_port()}"]\n')
    launcher = spawn("up", "--stack", str(stack), "--grace", "3")
    lines: list[str] = []
    reader = _collect(launcher, lines)
    pids: list[int] = []
    try:
        with _open_when_up(ZenohConfig(connect=[ep])) as session:
            session.declare_subscriber(f"cf/{VEHICLE}/health/bridge",
                                       lambda s: pids.append(codec_for(Health).decode(s.payload.to_bytes()).pid))
            deadline = time.monotonic() + 60
            while not pids and time.monotonic() < deadline:
                time.sleep(0.1)
            assert pids, "".join(lines)
            first = pids[-1]
            os.kill(first, signal.SIGKILL)
            deadline = time.monotonic() + 60
            while (not pids or pids[-1] == first) and time.monotonic() < deadline:
                time.sleep(0.1)
            assert pids[-1] != first, "".join(lines)
    finally:
        stop(launcher, timeout_s=15)
        reader.join(5)
    assert "bridge exited with code -9; restarting in 0.5 s" in "".join(lines)


def test_a_companion_stack_without_its_keys_stops_at_the_router_naming_the_file(tmp_path):
    ep = f"tls/127.0.0.1:{free_port()}"
    stack = tmp_path / "stack.toml"
    stack.write_text(f'vehicle = "{VEHICLE}"\n[zenoh]\nmode = "client"\nconnect = ["{ep}"]\n'
                     f'tls_dir = "{tmp_path / "nokeys"}"\n'
                     f'[[services]]\nname = "router"\ncommand = "router"\n'
                     f'args = ["--config-file", "{DEPLOY_ZENOH / "router-tls.json5"}", "--listen", "{ep}"]\n\n'
                     f'[[services]]\nname = "{PONG}"\ncommand = "selfcheck"\nargs = ["--role", "pong"]\n')
    r = subprocess.run([sys.executable, "-m", "services.runtime.cli", "up", "--stack", str(stack)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    assert "no ca.pem for identity 'router'" in r.stderr and "router exited with code 2" in r.stderr, r.stderr
    assert f"starting {PONG}" not in r.stderr and "Traceback" not in r.stderr
