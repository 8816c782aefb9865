"""Real processes on a real Zenoh session: typed exchange peer-to-peer and through
`contractflight router`, clean SIGTERM exit, liveliness, `echo` and `status`."""
from __future__ import annotations

import subprocess
import time

import pytest

from schemas import StateEstimate
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.selfcheck import VEHICLE, run_selfcheck
from services.runtime.session import open_session
from tests.procs import free_endpoint, running, spawn, stop


@pytest.mark.parametrize("via", ["peer", "router"])
def test_two_processes_exchange_typed_messages(via):
    f = run_selfcheck(via=via, n_ping=200, n_frames=40, frame_rate_hz=40.0)
    assert f.rtt_n == 200 and f.rtt_lost == 0
    assert f.frames_received >= 36  # best effort: a rare drop is allowed, not a silent stall
    assert f.rtt_p50_us > 0  # the figures themselves are tests/bench/bench_bus.py's


def test_node_exits_cleanly_on_sigterm_and_its_token_goes():
    """SIGTERM -> exit code 0 by itself (stop() kills a process that hangs: rc -9); how soon is
    the worker's bounded wait, asserted in test_thread_driver.py."""
    ep = free_endpoint()
    with open_session(ZenohConfig(listen=[ep])) as session:
        watcher = LivelinessWatcher(session, VEHICLE)
        proc = spawn("selfcheck", "--role", "pong", "--connect", ep)
        try:
            came_up = watcher.wait_for("selfcheck-pong", True, 20)
            assert came_up, proc.stdout.read() if proc.poll() and proc.stdout else ""
            time.sleep(0.5)
        finally:
            rc, took = stop(proc)
        assert rc == 0, f"exit code {rc} after {took:.2f} s"
        assert watcher.wait_for("selfcheck-pong", False, 10.0)


def test_echo_prints_what_another_process_publishes():
    ep = free_endpoint()
    with open_session(ZenohConfig(listen=[ep])) as session:
        bus = Bus(session, "v7")
        pub = bus.publisher(StateEstimate)
        proc = spawn("echo", "state/estimate", "--vehicle", "v7", "--connect", ep, "--count", "3")
        try:
            deadline = time.monotonic() + 20
            while proc.poll() is None and time.monotonic() < deadline:
                pub.put(StateEstimate(stamp_ns=42, position_ned_m=(1.5, -2.0, -1.0),
                                      velocity_ned_mps=(0.0, 0.0, 0.0), covariance=[0.0] * 36, frame_seq=9))
                time.sleep(0.05)
            out, _ = proc.communicate(timeout=5)
        finally:
            stop(proc)
        lines = [ln for ln in out.splitlines() if ln.startswith("cf/v7/state/estimate")]
        assert len(lines) == 3, out
        assert "StateEstimate" in lines[0] and "position_ned_m=[1.5, -2.0, -1.0]" in lines[0]
        assert "frame_seq=9" in lines[0]


def test_status_shows_a_running_node_with_its_health():
    ep = free_endpoint()
    with running("router", "--listen", ep, "--vehicle", VEHICLE):
        with running("selfcheck", "--role", "pong", "--connect", ep):
            out = subprocess.run(
                [*_cli(), "status", "--once", "--wait", "4", "--vehicle", VEHICLE, "--connect", ep],
                capture_output=True, text=True, timeout=60).stdout
    row = [ln for ln in out.splitlines() if ln.startswith("selfcheck-pong")]
    assert row, out
    assert "yes" in row[0] and "running" in row[0]


def test_help_lists_every_command():
    out = subprocess.run([*_cli(), "--help"], capture_output=True, text=True, timeout=30).stdout
    for cmd in ("router", "echo", "status", "sim", "vo", "fusion", "mpc", "demo"):
        assert f"  {cmd}" in out


def test_unknown_command_and_bad_stack_are_clear_errors(tmp_path):
    r = subprocess.run([*_cli(), "fly-to-the-moon"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "unknown command" in r.stderr
    bad = tmp_path / "stack.toml"
    bad.write_text("[zenoh]\nconnect = 7\n")
    r = subprocess.run([*_cli(), "echo", "clock", "--stack", str(bad)], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "zenoh.connect = 7" in r.stderr


def _cli() -> list[str]:
    import sys

    return [sys.executable, "-m", "services.runtime.cli"]


def test_garbage_on_the_wire_is_counted_and_the_node_lives_on():
    """Raw junk published on a node's input topic: decode errors in its Health, no crash."""
    import numpy as np

    from schemas.codec import codec_for
    from schemas.messages import Health

    ep = free_endpoint()
    rng = np.random.default_rng(1)
    with open_session(ZenohConfig(listen=[ep])) as session:
        watcher = LivelinessWatcher(session, VEHICLE)
        health = []
        session.declare_subscriber(f"cf/{VEHICLE}/health/selfcheck-pong",
                                   lambda s: health.append(codec_for(Health).decode(s.payload.to_bytes())))
        proc = spawn("selfcheck", "--role", "pong", "--connect", ep)
        try:
            assert watcher.wait_for("selfcheck-pong", True, 20)
            time.sleep(0.5)
            for _ in range(500):
                session.put(f"cf/{VEHICLE}/state/estimate", rng.bytes(int(rng.integers(0, 200))))
            deadline = time.monotonic() + 6
            while time.monotonic() < deadline and not (health and health[-1].decode_errors >= 500):
                time.sleep(0.2)
            assert proc.poll() is None, "the node died"
        finally:
            rc, _ = stop(proc)
        assert health and health[-1].decode_errors == 500
        assert rc == 0


def test_a_retried_command_is_acted_on_once_and_answered_again():
    """`contractflight cmd` resends until answered: the node must not act twice."""
    from schemas.messages import Command, CommandReply

    ep = free_endpoint()
    with open_session(ZenohConfig(listen=[ep])) as session:
        watcher = LivelinessWatcher(session, VEHICLE)
        bus = Bus(session, VEHICLE)
        replies: list[CommandReply] = []
        bus.subscribe("cmd/{service}/reply", replies.append, service="selfcheck-pong")
        pub = bus.publisher("cmd/{service}", "selfcheck-pong")
        proc = spawn("selfcheck", "--role", "pong", "--connect", ep)
        try:
            assert watcher.wait_for("selfcheck-pong", True, 20)
            time.sleep(0.5)
            for _ in range(3):
                pub.put(Command(target="selfcheck-pong", verb="frobnicate", request_id=77))
                time.sleep(0.3)
            pub.put(Command(target="selfcheck-pong", verb="shutdown", request_id=78))
            rc = proc.wait(5)
        finally:
            stop(proc)
        assert rc == 0
        mine = [r for r in replies if r.request_id == 77]
        assert len(mine) == 3 and all(not r.ok and "unknown verb" in r.message for r in mine)
        assert len({r.seq for r in mine}) == 3  # answered again each time...
        assert len({r.stamp_ns for r in mine}) == 1  # ...with the one reply computed the first time


def test_the_zenoh_bus_has_the_same_liveliness_methods_as_the_local_one():
    """Bus.declare_alive / watch_liveliness (what Node uses on either transport)."""
    import queue

    ep = free_endpoint()
    seen: queue.Queue = queue.Queue()
    with open_session(ZenohConfig(listen=[ep])) as a, open_session(ZenohConfig(connect=[ep])) as b:
        watcher = Bus(a, "lv").watch_liveliness(lambda s, alive: seen.put((s, alive)))
        token = Bus(b, "lv").declare_alive("fusion")
        assert seen.get(timeout=20) == ("fusion", True) and watcher.alive() == {"fusion"}
        token.undeclare()
        assert seen.get(timeout=20) == ("fusion", False)
        pub = Bus(b, "lv").publisher(StateEstimate)
        assert not pub.matched
        Bus(a, "lv").subscribe(StateEstimate, lambda m: None)
        deadline = time.monotonic() + 20
        while not pub.matched and time.monotonic() < deadline:
            time.sleep(0.05)
        assert pub.matched
        watcher.close()
        watcher.close()   # a second close does nothing
