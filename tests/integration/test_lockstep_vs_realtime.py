"""The same short flight flown twice by the same nodes: once in lockstep in one process
(deploy/stacks/lockstep-injected.toml on the in-process bus), once in real time as separate
processes over Zenoh (the same stack file with clock = "wall", a router, the sim's MAVLink
over UDP; `contractflight up`). The operator sequence is the same (offboard, arm, takeoff,
start). The MPC's setpoint sequences agree within the real-time jitter and the same modes
are chosen.

Why the two differ at all: in real time the frame instants fall at another phase of the
sim's physics and control grid, the setpoints reach the sim's autopilot over UDP after the
bridge's LET timer (wall-clock wake-up jitter, ~0.1-2 ms here, far more on a loaded
machine), the take-off starts at another instant of the wind and sensor noise, and the
injected estimator draws its errors from a stream shifted by the frames seen before the
command, and in real time its frame instants are the first truth messages at or after kT
(up to a truth period late). None of that is a wiring difference; all of it is real-time
jitter, and it enters the input through the estimate the MPC acts on: the paper profile's
errors (epsilon ~1-2 cm, sigma below) and a few ms of timing move the MPC's tilt by
thousandths of a radian frame to frame. Measured (the hourglass at its own speed, RAMPC
alpha = 0.01): median |d roll| 0.004, |d pitch| 0.006 rad, |d thrust_accel| 0.023 m/s^2;
rms 0.006 / 0.008 rad / 0.034 m/s^2; position error rms 1.3 vs 1.4 cm. Tolerances ~4x
that, for a loaded machine: median <= 0.02 rad / 0.15 m/s^2, rms <= 0.03 rad / 0.2 m/s^2;
the two sequences correlate (> 0.8 on roll and pitch); the modes chosen agree on >= 90 %
of the frames and the same set of modes is used. (Flown twice as fast, the hourglass drives
the tilt into its 30 degree limit and the two flights part after the first saturation: a
chaotic regime, not a comparison of wiring.)
"""
from __future__ import annotations

import re
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import tomli_w

from schemas.stack import ZenohConfig
from services.experiment.config import FlightConfig, Setting
from services.experiment.flight import Flight
from services.experiment.recorder import FlightLog, FlightRecorder
from services.runtime.bus import Bus
from services.runtime.cmd_cmd import send_command
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import open_session
from tests.procs import free_port, spawn, stop

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("sim", "bridge", "vo", "fusion", "mpc")
SETTING = Setting(controller="rampc", alpha=0.01)   # switches modes on the hourglass
FLIGHT = FlightConfig(takeoff_s=2.0, settle_s=1.0, extra_s=0.0, seed=5)
#: the setpoint tolerances (module doc) [rad, rad, m/s^2]
MEDIAN_TOL = np.array([0.02, 0.02, 0.15])
RMS_TOL = np.array([0.03, 0.03, 0.2])


def realtime_stack(tmp_path: Path, flight: Flight, router: str) -> Path:
    """deploy/stacks/lockstep-injected.toml as processes: clock = "wall", a router, the sim
    on UDP ports of its own, the bridge listening there, the flight's MPC config as a file."""
    mpc_toml = tmp_path / "mpc.toml"
    mpc_toml.write_text(tomli_w.dumps(msgspec.to_builtins(flight.mpc_cfg)))
    offboard, gcs = free_port(), free_port()
    text = (ROOT / flight.cfg.stack).read_text()
    text = text.replace('clock = "lockstep"', 'clock = "wall"').replace('"../', f'"{ROOT}/deploy/')
    text = text.replace('"--mavlink", "inproc:v1-fcu"', f'"--offboard-port", "{offboard}", "--gcs-port", "{gcs}", '
                                                           '"--udp-local-ports", "0", "0"')
    text = text.replace('"inproc:v1-fcu"', f'"udpin:127.0.0.1:{offboard}"')
    text = re.sub(r'config = "[^"]*mpc.toml"', f'config = "{mpc_toml}"', text)
    seed = f'"--seed", "{flight.cfg.seed}", '
    text = text.replace('args = ["--personality"', f'args = [{seed}"--personality"')
    text = text.replace("[[services]]", f'[zenoh]\nmode = "peer"\nconnect = ["{router}"]\n\n[[services]]\n'
                        f'name = "router"\ncommand = "router"\nargs = ["--listen", "{router}"]\n\n[[services]]', 1)
    path = tmp_path / "realtime.toml"
    path.write_text(text)
    return path


def fly_realtime(tmp_path: Path, flight: Flight) -> FlightRecorder:
    router = f"tcp/127.0.0.1:{free_port()}"
    stack = realtime_stack(tmp_path, flight, router)
    vo_cfg = tmp_path / "vo.toml"
    vo_cfg.write_text(tomli_w.dumps(msgspec.to_builtins(flight.configs["vo"])))
    stack.write_text(re.sub(r'config = "[^"]*injected-paper.toml"', f'config = "{vo_cfg}"', stack.read_text()))
    log = (tmp_path / "up.log").open("w")
    launcher = spawn("up", "--stack", str(stack), "--grace", "3", env={"CF_LOG": "WARNING"}, stdout=log)
    rec = FlightRecorder()
    try:
        time.sleep(1.0)
        with open_session(ZenohConfig(connect=[router])) as session:
            bus = Bus(session, "v1")
            watcher = LivelinessWatcher(session, "v1")
            rec.attach(lambda what, cb: bus.subscribe(what, cb))
            for s in SERVICES:
                assert watcher.wait_for(s, True, 120), f"{s} did not come up: {watcher.alive()}"
            _wait(lambda: rec.fcu and rec.fcu[-1].connected, 20, "the bridge found no autopilot")
            for service, verb, value in (("bridge", "offboard", 0.0), ("bridge", "arm", 0.0),
                                         ("mpc", "takeoff", FLIGHT.takeoff_s)):
                reply = send_command(bus, service, verb, value=value, timeout_s=20)
                assert reply is not None and reply.ok, (verb, reply)
            time.sleep(FLIGHT.takeoff_s + FLIGHT.settle_s)
            reply = send_command(bus, "mpc", "start", timeout_s=20)
            assert reply is not None and reply.ok, reply
            n = flight.n_scored
            _wait(lambda: rec.reference_frames >= n + 2 or rec.failsafe(), 3 * n * 0.05 + 10, "reference frames")
            assert not rec.failsafe(), rec.failsafe()
            watcher.close()
            bus.close()
    finally:
        rc, _ = stop(launcher, timeout_s=15)
        log.close()
    assert rc == 0, (tmp_path / "up.log").read_text()[-3000:]
    return rec


def _wait(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not cond():
        time.sleep(0.05)
    assert cond(), f"timed out waiting: {what}"


def _q(flight: Flight) -> np.ndarray:
    return np.r_[flight.mpc_cfg.cost.q_pos, flight.mpc_cfg.cost.q_vel]


@pytest.mark.slow
def test_a_flight_in_lockstep_and_in_real_time_gives_the_same_setpoints_within_jitter(tmp_path):
    lockstep = Flight(SETTING, FLIGHT)
    lockstep.run()
    lk: FlightLog = lockstep.log
    realtime = Flight(SETTING, FLIGHT)
    rt = fly_realtime(tmp_path, realtime).scored(lockstep.n_scored, realtime.trajectory, _q(realtime))
    a, b = lk.arrays(), _matched(lk.arrays(), rt.arrays())
    d = np.abs(b["u"] - a["u"])
    median, rms = np.median(d, axis=0), np.sqrt(np.mean(d ** 2, axis=0))
    print(f"median |du| {median}, rms {rms}; position error rms lockstep {_rms_pos(a):.3f} m, "
          f"real time {_rms_pos(b):.3f} m; frame time offsets {np.abs(b['t_s'] - a['t_s']).max() * 1e3:.1f} ms max; "
          f"modes {np.unique(a['mode'], return_counts=True)} / {np.unique(b['mode'], return_counts=True)}")
    assert np.all(median <= MEDIAN_TOL), median
    assert np.all(rms <= RMS_TOL), rms
    for axis in (0, 1):
        assert np.corrcoef(a["u"][:, axis], b["u"][:, axis])[0, 1] > 0.8
    same_mode = np.mean(a["mode"] == b["mode"])
    assert same_mode >= 0.9, (same_mode, a["mode"], b["mode"])
    assert set(a["mode"]) == set(b["mode"])


def _matched(a: dict, b: dict) -> dict:
    """b's frames at a's frame times: frame k of the lockstep flight is at exactly k T after
    t0; in real time the injected estimator samples the first truth message at or after each
    instant (jitter of a truth period), and a frame may be missed. Each of a's frames gets b's
    nearest one, which must be within half a frame period; at most 5 % may be missing."""
    idx = np.clip(np.searchsorted(b["t_s"], a["t_s"]), 1, len(b["t_s"]) - 1)
    near = np.where(np.abs(b["t_s"][idx - 1] - a["t_s"]) < np.abs(b["t_s"][idx] - a["t_s"]), idx - 1, idx)
    off = np.abs(b["t_s"][near] - a["t_s"])
    assert np.mean(off < 0.025) >= 0.95, off.max()
    assert len(set(near)) >= 0.95 * len(near)
    return {k: v[near] for k, v in b.items()}


def _rms_pos(a: dict) -> float:
    return float(np.sqrt(np.mean(np.sum((a["x_true"] - a["x_ref"])[:, :3] ** 2, axis=1))))
