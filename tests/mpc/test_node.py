"""`contractflight mpc run` as a real process on a real Zenoh session: before the operator's
`start` it sends nothing; after it each StateEstimate for frame k (a hover at 1 m) gives an
AttitudeSetpoint applied at t_s,k + delta_k + L (the downstream latency budget), a Contract from frame k + 1 and a
ControllerStatus; a NaN estimate gives no setpoint and a flag; SIGTERM ends it within a
second. The phase core (services/mpc/phases.py): the reference clock starts at the first
frame stamped at or after `start`; the take-off reference climbs from where the vehicle is."""
from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import tomli_w

from schemas import StateEstimate
from schemas.messages import AttitudeSetpoint, Contract, ControllerStatus, Health
from schemas.stack import ServiceSpec, StackConfig, ZenohConfig
from services.mpc.phases import (
    BLIND_CLIMB_MPS2,
    DEFAULT_TAKEOFF_S,
    IDLE,
    REFERENCE,
    TAKEOFF,
    TAKEOFF_FLAG,
    FlightPhases,
    no_estimate_setpoint,
)
from services.runtime.bus import Bus
from services.runtime.cmd_cmd import send_command
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.lockstep import LockstepStack
from services.runtime.session import open_session
from tests.mpc.conftest import PROFILE
from tests.procs import free_endpoint, spawn, stop

VEHICLE = "mpctest"
HOVER_NED_M = (0.0, 0.0, -1.0)
#: the node builds (or loads) its sets in setup, before it is alive; a cold cache takes seconds
STARTUP_S = 120.0
PERIOD_NS = 50_000_000


class Inbox:
    """What the test's subscribers received, by type, with a condition to wait on."""

    def __init__(self) -> None:
        self.got: dict[type, list] = {AttitudeSetpoint: [], Contract: [], ControllerStatus: [],
                                      Health: []}
        self.cond = threading.Condition()

    def sink(self, msg) -> None:
        with self.cond:
            self.got[type(msg)].append(msg)
            self.cond.notify_all()

    def wait(self, pred, timeout_s: float):
        """The first message for which pred(inbox) returns not None, or None at timeout."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while (found := pred(self)) is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)
            return found

    def status_for(self, k: int):
        return lambda box: next((s for s in box.got[ControllerStatus] if s.frame_seq == k), None)


def _config_file(tmp_path: Path, config) -> Path:
    """The test's MPC config: its warm set cache, a hover reference at 1 m."""
    traj = tmp_path / "hover.toml"
    traj.write_text(tomli_w.dumps({"name": "hover", "waypoints": [
        {"t_s": 0.0, "position_ned_m": list(HOVER_NED_M), "velocity_ned_mps": [0.0] * 3},
        {"t_s": 60.0, "position_ned_m": list(HOVER_NED_M), "velocity_ned_mps": [0.0] * 3}]}))
    cfg = msgspec.structs.replace(config, trajectory=str(traj),
                                  profile_path=str(Path(PROFILE).resolve()))
    path = tmp_path / "mpc.toml"
    path.write_text(tomli_w.dumps(msgspec.to_builtins(cfg)))
    return path


def _estimate(k: int, stamp_ns: int, mode_id: int, position=HOVER_NED_M) -> StateEstimate:
    return StateEstimate(stamp_ns=stamp_ns, position_ned_m=position, velocity_ned_mps=(0.0,) * 3,
                         covariance=[0.0] * 36, kind="frame", frame_seq=k, mode_id=mode_id)


def _wait_until_serving(pub, box: Inbox, proc, t0_ns: int, mode_id: int, first_k: int = 0) -> int:
    """Publish estimates for frames first_k, ... until the node answers one; returns the next k."""
    deadline = time.monotonic() + STARTUP_S
    k = first_k
    while time.monotonic() < deadline and proc.poll() is None:
        pub.put(_estimate(k, t0_ns + k * PERIOD_NS, mode_id))
        if box.wait(box.status_for(k), 0.2) is not None:
            return k + 1
        k += 1
    raise AssertionError(f"the MPC node never answered (exit code {proc.poll()})")


@pytest.fixture
def node(tmp_path, robust, config):
    """The running node (its sets already in the session's cache), a bus, the inbox."""
    path = _config_file(tmp_path, config)
    ep = free_endpoint()
    log = (tmp_path / "mpc.log").open("w")
    with open_session(ZenohConfig(listen=[ep])) as session:
        bus = Bus(session, VEHICLE)
        box = Inbox()
        for t in (AttitudeSetpoint, Contract, ControllerStatus):
            bus.subscribe(t, box.sink)
        bus.subscribe("health/{service}", box.sink, service="mpc")
        watcher = LivelinessWatcher(session, VEHICLE)
        proc = spawn("mpc", "run", "--config", str(path), "--connect", ep, "--vehicle", VEHICLE,
                     stdout=log)
        try:
            yield proc, bus, box, watcher
        finally:
            stop(proc)
            log.close()
            bus.close()


def test_mpc_node_answers_each_frame_flags_nan_and_exits_on_sigterm(node, profile, config, tmp_path):
    proc, bus, box, watcher = node
    pub = bus.publisher(StateEstimate)
    mode_id = profile.usable_modes()[-1].id
    assert watcher.wait_for("mpc", True, STARTUP_S), (tmp_path / "mpc.log").read_text()
    t0_ns = time.monotonic_ns()  # the stack clock (WallClock) of every process on this host
    for k in range(3):  # on the ground, before any command: nothing sent
        pub.put(_estimate(k, t0_ns - (3 - k) * PERIOD_NS, mode_id))
    time.sleep(0.5)
    assert not box.got[AttitudeSetpoint] and not box.got[ControllerStatus]
    reply = send_command(bus, "mpc", "start", timeout_s=10.0)
    assert reply is not None and reply.ok, reply
    t0_ns = time.monotonic_ns()  # frames stamped after the command fly the reference
    k0 = _wait_until_serving(pub, box, proc, t0_ns, mode_id, first_k=3)
    assert status_flags_ok(box, k0 - 1)
    budget_s = config.downstream_latency_s
    assert budget_s > 0.0
    delta_ns = {m.id: round((m.delta_s + budget_s) * 1e9) for m in profile.usable_modes()}
    for k in range(k0, k0 + 10):
        stamp = t0_ns + k * PERIOD_NS
        pub.put(_estimate(k, stamp, mode_id))
        status = box.wait(box.status_for(k), 10.0)
        assert status is not None, f"no ControllerStatus for frame {k}"
        sp = box.wait(lambda b, k=k: next((s for s in b.got[AttitudeSetpoint] if s.frame_seq == k), None), 2.0)
        contract = box.wait(lambda b, k=k: next((c for c in b.got[Contract] if c.from_frame_seq == k + 1), None),
                            2.0)
        assert sp is not None and contract is not None
        assert sp.stamp_ns == stamp and sp.mode_id == mode_id
        assert sp.apply_at_ns == stamp + delta_ns[mode_id]
        assert max(abs(sp.roll_rad), abs(sp.pitch_rad)) < 0.02  # hover: level
        assert abs(sp.thrust_accel_mps2) < 0.2
        assert contract.mode_id == status.chosen_mode and contract.mode_id in delta_ns
        assert status.fallback == "" and all(status.feasible)
        assert len(status.costs) == len(delta_ns)
        mode_id = contract.mode_id  # the next frame runs under the contract just given
    k_nan = k0 + 10
    pub.put(_estimate(k_nan, t0_ns + k_nan * PERIOD_NS, mode_id, (math.nan, 0.0, -1.0)))
    status = box.wait(box.status_for(k_nan), 10.0)
    assert status is not None and "nan_estimate" in status.flags and status.fallback == "hold"
    health = box.wait(lambda b: next((h for h in b.got[Health] if "nan_estimate" in h.flags),
                                     None), 3.0)
    assert health is not None and health.state == "degraded"
    time.sleep(0.3)
    assert not [s for s in box.got[AttitudeSetpoint] if s.frame_seq == k_nan]
    rc, took = stop(proc)     # SIGTERM; a node that hangs is killed after 5 s (rc -9)
    assert rc == 0, f"exit code {rc} after {took:.2f} s: " + (tmp_path / "mpc.log").read_text()


def status_flags_ok(box: Inbox, k: int) -> bool:
    """Frames after `start` are flown on the reference: no take-off flag."""
    status = box.status_for(k)(box)
    return status is not None and TAKEOFF_FLAG not in status.flags


GOAL = np.array([0.5, -0.5, -1.0, 0.0, 0.0, 0.0])  # r(0): [p, v]


def test_the_reference_clock_starts_at_the_first_frame_stamped_at_or_after_start():
    ph = FlightPhases(GOAL)
    ground = np.zeros(6)
    assert ph.on_frame(0, ground) == IDLE
    ok, _ = ph.command_start(now_ns=120)
    assert ok and not ph.command_start(now_ns=130)[0]  # once
    assert ph.on_frame(100, ground) == IDLE and ph.start_ns is None  # taken before the command
    assert ph.on_frame(150, ground) == REFERENCE and ph.start_ns == 150
    assert ph.on_frame(200, ground) == REFERENCE and ph.start_ns == 150
    assert not ph.command_takeoff(3.0)[0]  # no take-off once the reference runs


def test_takeoff_is_a_min_jerk_climb_from_the_first_estimate_after_the_command_to_r0():
    ph = FlightPhases(GOAL)
    assert ph.command_takeoff(2.0)[0] and ph.takeoff_s == 2.0
    ground = np.zeros(6)
    assert ph.takeoff_reference(0, 15, 0.05) is None  # no estimate since the command yet
    assert ph.on_frame(1_000_000_000, ground) == TAKEOFF
    ref = ph.takeoff_reference(1_000_000_000, 15, 0.05)
    assert ref is not None and ref.shape == (16, 6)
    np.testing.assert_allclose(ref[0], ground, atol=1e-12)  # starts where the vehicle is, at rest
    half = ph.takeoff_reference(2_000_000_000, 15, 0.05)
    assert half is not None
    mid = half[0]  # half-way: the midpoint, climbing
    np.testing.assert_allclose(mid[:3], 0.5 * GOAL[:3], atol=1e-12)
    assert mid[5] < 0.0 and abs(mid[5]) == pytest.approx(1.875 * 1.0 / 2.0)  # min-jerk peak 15/8 mean speed
    done = ph.takeoff_reference(5_000_000_000, 15, 0.05)
    assert done is not None
    np.testing.assert_allclose(done, np.tile(GOAL, (16, 1)), atol=1e-12)  # then hover at r(0)
    assert ph.on_frame(1_050_000_000, GOAL) == TAKEOFF  # the climb is planned once
    again = ph.takeoff_reference(1_000_000_000, 15, 0.05)
    assert again is not None
    np.testing.assert_allclose(again[0], ground, atol=1e-12)


def test_a_takeoff_without_any_estimate_is_a_level_blind_climb(profile):
    ph = FlightPhases(GOAL)
    ph.command_takeoff(0.0)
    assert ph.takeoff_s == DEFAULT_TAKEOFF_S
    nan = np.full(6, np.nan)
    assert ph.on_frame(0, nan) == TAKEOFF and ph.takeoff_reference(0, 15, 0.05) is None
    np.testing.assert_array_equal(ph.no_estimate_u(), [0.0, 0.0, BLIND_CLIMB_MPS2])
    ph.on_frame(50_000_000, np.r_[0.0, 0.0, -0.3, 0.0, 0.0, -0.5])
    np.testing.assert_array_equal(ph.no_estimate_u(), [0.0, 0.0, 0.0])  # after a fix, a loss: hover thrust
    mode = profile.usable_modes()[0]
    sp = no_estimate_setpoint(profile, ph.no_estimate_u(), 1_500_000_000, 30, mode.id, 0.004)
    assert sp.apply_at_ns == 1_500_000_000 + round((mode.delta_s + 0.004) * 1e9) and sp.mode_id == mode.id
    assert sp.frame_seq == 30 and sp.thrust_accel_mps2 == 0.0


def test_in_lockstep_a_take_off_without_estimates_climbs_blind_and_flies_them_when_they_come(tmp_path, robust,
                                                                                             config):
    """The MpcNode alone on a LockstepStack: after `takeoff` with no estimate, a level blind
    climb every frame period once 2 periods passed without one, with increasing frame_seq
    (the bridge admits no other); estimates that then come (whatever their frame_seq, the
    estimator's own count) are flown by the MPC, none ignored."""
    cfg = msgspec.structs.replace(config, trajectory=str(_config_file(tmp_path, config).with_name("hover.toml")),
                                  profile_path=str(Path(PROFILE).resolve()))
    stack = StackConfig(vehicle=VEHICLE, clock="lockstep", services=[ServiceSpec(name="mpc", command="mpc",
                                                                                 args=["run"])])
    sps: list[AttitudeSetpoint] = []
    statuses: list[ControllerStatus] = []
    with LockstepStack(stack, configs={"mpc": cfg}) as ls:
        ls.tap(AttitudeSetpoint, sps.append)
        ls.tap(ControllerStatus, statuses.append)
        pub = ls.bus.publisher(StateEstimate)
        reply = ls.command("mpc", "takeoff", value=2.0)
        assert reply is not None and reply.ok
        ls.run_for(0.5)
        blind = list(sps)
        assert len(blind) >= 7 and all(sp.roll_rad == sp.pitch_rad == 0.0 for sp in blind)
        assert all(sp.thrust_accel_mps2 == BLIND_CLIMB_MPS2 for sp in blind)
        assert [sp.frame_seq for sp in blind] == list(range(len(blind)))
        t0 = ls.now_ns()
        for i, k in enumerate(range(2, 12)):  # the estimator's frames 2.. (fewer than the blind setpoints)
            ls.run_until(t0 + i * PERIOD_NS)
            pub.put(_estimate(k, t0 + i * PERIOD_NS, 3, position=(0.0, 0.0, -0.2)))
        ls.run_for(0.01)
    flown = [s for s in statuses if TAKEOFF_FLAG in s.flags]
    assert [s.frame_seq for s in flown] == list(range(2, 12))  # every estimate flown
    assert all(sp.thrust_accel_mps2 != BLIND_CLIMB_MPS2 for sp in sps[len(blind):] if sp.frame_seq >= 2)
