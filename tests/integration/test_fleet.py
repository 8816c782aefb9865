"""Three vehicles on one Zenoh router, each its whole SITL stack as real processes
(deploy/stacks/fleet/: router.toml, v1.toml, v2.toml, v3.toml started with
`contractflight up`; copies on free ports). A recorder of every key (``cf/**``) runs
beside them. Only v1 is armed and takes off:

- keys are isolated: setpoints exist on cf/v1 only, v2 and v3 stay disarmed on the ground,
  every node's Health names only its own vehicle's keys, commands reached v1 only;
- `status --all-vehicles --json` lists every service of the three vehicles alive, and
  `echo --all-vehicles --json` prints fcu/status of all three;
- v1's stack file says ``record = true``: its recording (made over Zenoh by the process the
  launcher started) reads back, every message decoding, log times monotonic per channel.
"""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest

from schemas.messages import GroundTruth, Health, VehicleStatus
from schemas.stack import ZenohConfig
from services.recorder.mcap_reader import read_recording, recording_info
from services.runtime.bus import Bus
from services.runtime.cmd_cmd import send_command
from services.runtime.launcher import wait_for_endpoint
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import open_session
from tests.procs import free_port, spawn, stop

ROOT = Path(__file__).resolve().parents[2]
FLEET = ROOT / "deploy" / "stacks" / "fleet"
VEHICLES = ("v1", "v2", "v3")
SERVICES = ("sim", "bridge", "vo", "fusion", "mpc")


def _fleet_files(tmp_path: Path, ep: str) -> dict[str, Path]:
    """The shipped fleet files on a free router endpoint and free MAVLink ports."""
    out = {}
    for name in ("router", *VEHICLES):
        text = (FLEET / f"{name}.toml").read_text().replace("tcp/127.0.0.1:7447", ep)
        text = text.replace('"../../', f'"{ROOT}/deploy/').replace('record_dir = "recordings"',
                                                                   f'record_dir = "{tmp_path / "v1-recordings"}"')
        for port in range(14540, 14553):
            text = text.replace(f'"{port}"', f'"{free_port()}"').replace(f":{port}\"", f":{free_port()}\"")
        out[name] = tmp_path / f"{name}.toml"
        out[name].write_text(text)
    for v in VEHICLES:   # the bridge listens where the sim sends
        text = out[v].read_text()
        offboard = text.split('"--offboard-port", "')[1].split('"')[0]
        out[v].write_text(text.replace(text.split("udpin:127.0.0.1:")[1].split('"')[0], offboard, 1))
    return out


def _cli(*args: str) -> subprocess.CompletedProcess:
    import sys

    return subprocess.run([sys.executable, "-m", "services.runtime.cli", *args], capture_output=True, text=True,
                          timeout=60, env={"CF_LOG": "WARNING", "PATH": "/usr/bin:/bin"})


@pytest.mark.slow
def test_three_vehicles_on_one_router_keep_their_keys_apart(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    files = _fleet_files(tmp_path, ep)
    all_keys = tmp_path / "all.mcap"
    quiet = {"CF_LOG": "WARNING"}
    procs = [spawn("up", "--stack", str(files["router"]), env=quiet)]
    try:
        assert wait_for_endpoint(ep, 30.0), "the router did not open its endpoint"
        procs.append(spawn("record", "--out", str(all_keys), "--topic", "cf/**", "--vehicle", "fleet",
                           "--connect", ep, env=quiet))
        procs += [spawn("up", "--stack", str(files[v]), env=quiet) for v in VEHICLES]
        with open_session(ZenohConfig(connect=[ep])) as session:
            truth: dict[str, list[GroundTruth]] = {v: [] for v in VEHICLES}
            status: dict[str, list[VehicleStatus]] = {v: [] for v in VEHICLES}
            buses = {v: Bus(session, v) for v in VEHICLES}
            for v, bus in buses.items():
                bus.subscribe(GroundTruth, truth[v].append)
                bus.subscribe(VehicleStatus, status[v].append)
            watchers = {v: LivelinessWatcher(session, v) for v in (*VEHICLES, "fleet")}
            assert watchers["fleet"].wait_for("record", True, 60)
            for v in VEHICLES:
                for s in (*SERVICES, *(("record",) if v == "v1" else ())):
                    assert watchers[v].wait_for(s, True, 120), f"{v}/{s} did not come up: {watchers[v].alive()}"
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not all(s and s[-1].connected for s in status.values()):
                time.sleep(0.2)
            for service, verb, value in (("bridge", "offboard", 0.0), ("bridge", "arm", 0.0), ("mpc", "takeoff", 2.0)):
                reply = send_command(buses["v1"], service, verb, value=value, timeout_s=20)
                assert reply is not None and reply.ok, (verb, reply)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and -truth["v1"][-1].position_ned_m[2] < 0.5:
                time.sleep(0.2)
            assert -truth["v1"][-1].position_ned_m[2] >= 0.5, "v1 should have climbed"
            st = _cli("status", "--all-vehicles", "--once", "--wait", "3", "--json", "--connect", ep)
            echo = _cli("echo", "fcu/status", "--all-vehicles", "--count", "30", "--json", "--connect", ep)
            for w in watchers.values():
                w.close()
            for bus in buses.values():
                bus.close()
        for v in ("v2", "v3"):   # on the ground, never armed
            assert max(-t.position_ned_m[2] for t in truth[v]) < 0.05, v
            assert not any(s.armed for s in status[v]), v
        assert any(s.armed for s in status["v1"])   # (a loaded machine may make it fail safe later)
    finally:
        for p in reversed(procs):
            stop(p, timeout_s=20)
    assert st.returncode == 0, st.stderr
    rows = json.loads(st.stdout)
    alive = {(r["vehicle"], r["service"]) for r in rows if r["alive"] and r["state"] in ("running", "degraded")}
    assert {(v, s) for v in VEHICLES for s in SERVICES} <= alive, sorted(alive)
    assert echo.returncode == 0, echo.stderr
    assert {json.loads(line)["key"].split("/")[1] for line in echo.stdout.splitlines()} == set(VEHICLES)
    _check_isolation(all_keys)
    [v1_file] = list((tmp_path / "v1-recordings").glob("v1-*.mcap"))
    _check_own_recording(v1_file)


def _check_isolation(path: Path) -> None:
    """The recording of every key: setpoints and commands on v1's keys only, and every
    node of a vehicle counted traffic on its own vehicle's keys only."""
    info = recording_info(path)
    keys = [t for t in info.channels if t.startswith("cf/")]
    assert {k.split("/")[1] for k in keys} >= set(VEHICLES)
    assert info.channels["cf/v1/control/setpoint"].count > 20
    for v in ("v2", "v3"):
        assert not [k for k in keys if k.startswith(f"cf/{v}/control/") or k.startswith(f"cf/{v}/cmd/")], v
        assert info.channels[f"cf/{v}/fcu/status"].count > 5 and info.channels[f"cf/{v}/sim/truth"].count > 50
    for r in read_recording(path, [f"cf/{v}/health/*" for v in VEHICLES]):
        h: Health = r.msg
        vehicle = r.topic.split("/")[1]
        foreign = [t.key for t in h.topics if t.count and not t.key.startswith(f"cf/{vehicle}/")]
        assert not foreign, (r.topic, foreign)


def _check_own_recording(path: Path) -> None:
    info = recording_info(path)
    assert not info.truncated and info.metadata["stack"]["vehicle"] == "v1"
    assert {t.split("/")[1] for t in info.channels} == {"v1"}
    assert info.channels["cf/v1/control/setpoint"].count > 20
    last: dict[str, int] = {}
    for r in read_recording(path):
        assert r.msg is not None
        assert r.log_time_ns >= last.get(r.topic, 0), r.topic
        last[r.topic] = r.log_time_ns
