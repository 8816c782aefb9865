"""The whole stack as separate processes in real time, launched by `contractflight up`:
router, sim (PX4 personality, real MAVLink over UDP), bridge, truth-injected contract
estimator, UKF fusion and contract MPC over Zenoh. Commands go through `cmd/bridge`
(offboard, arm) and `cmd/mpc` (takeoff, start). It takes off, flies the hourglass near its
reference, and when the MPC process is killed the bridge fails safe (DESIGN.md §6: level
hover, then the autopilot's safe mode, a controlled descent) and says so on fcu/status."""
from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from schemas.messages import GroundTruth, Health, VehicleStatus
from schemas.stack import ZenohConfig
from services.runtime.bus import Bus
from services.runtime.cmd_cmd import send_command
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import open_session
from tests.procs import free_port, spawn, stop

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("sim", "bridge", "vo", "fusion", "mpc")


def _stack_file(tmp_path: Path, ep: str, offboard_port: int, gcs_port: int) -> Path:
    text = (ROOT / "deploy" / "stacks" / "sitl.toml").read_text()
    text = text.replace('tcp/127.0.0.1:7447', ep).replace('"../', f'"{ROOT}/deploy/')
    text = text.replace('args = ["--personality", "px4", "--no-camera"]',
                        f'args = ["--personality", "px4", "--no-camera", "--offboard-port", "{offboard_port}", '
                        f'"--gcs-port", "{gcs_port}", "--udp-local-ports", "0", "0"]')
    text = text.replace('"udpin:127.0.0.1:14540"', f'"udpin:127.0.0.1:{offboard_port}"')
    path = tmp_path / "sitl.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_stack_takes_off_tracks_and_fails_safe_when_the_mpc_dies(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    stack = _stack_file(tmp_path, ep, free_port(), free_port())
    launcher = spawn("up", "--stack", str(stack), "--grace", "3", env={"CF_LOG": "WARNING"})
    try:
        time.sleep(1.0)
        with open_session(ZenohConfig(connect=[ep])) as session:
            bus = Bus(session, "v1")
            watcher = LivelinessWatcher(session, "v1")
            truth: list[GroundTruth] = []
            status: list[VehicleStatus] = []
            health: dict[str, Health] = {}
            bus.subscribe(GroundTruth, truth.append)
            bus.subscribe(VehicleStatus, status.append)
            bus.subscribe("health/{service}", lambda h: health.__setitem__(h.service, h), service="*")
            for s in SERVICES:
                assert watcher.wait_for(s, True, 60), f"{s} did not come up: {watcher.alive()}"
            time.sleep(2.0)
            for service, verb, value in (("bridge", "offboard", 0.0), ("bridge", "arm", 0.0), ("mpc", "takeoff", 2.0)):
                reply = send_command(bus, service, verb, value=value, timeout_s=20)
                assert reply is not None and reply.ok, (verb, reply)
            time.sleep(3.0)  # take off to the reference's start, hover
            reply = send_command(bus, "mpc", "start", timeout_s=20)
            assert reply is not None and reply.ok, reply
            time.sleep(11.0)  # fly the hourglass
            alt = -np.array([t.position_ned_m[2] for t in truth[-200:]])
            horizontal = np.array([t.position_ned_m[:2] for t in truth[-200:]])
            assert 0.7 < alt.mean() < 1.3, alt.mean()
            assert np.abs(horizontal).max() < 1.5  # the hourglass spans +-0.75 m
            assert np.ptp(horizontal, axis=0).max() > 0.3, "it should be flying the pattern"
            assert status and status[-1].offboard and status[-1].failsafe == ""
            os.kill(health["mpc"].pid, signal.SIGKILL)
            deadline = time.monotonic() + 5.0
            while time.monotonic() < deadline and not status[-1].failsafe:
                time.sleep(0.05)
            assert "mpc" in status[-1].failsafe, status[-1].failsafe
            n = len(truth)
            time.sleep(3.0)
            descent = np.array([t.velocity_ned_mps[2] for t in truth[n:]])
            assert descent.max() < 1.2, "a controlled descent, not a fall"
            assert status[-1].mode in ("AUTO.LAND", "AUTO.LOITER", "POSCTL", "ALTCTL"), status[-1].mode
            watcher.close()
            bus.close()
    finally:
        rc, took = stop(launcher, timeout_s=15)
    assert rc == 0
