"""The autopilot's own estimate as a position source (issue 11 point 4, bridge/fcu_estimate.py):
the real sim's LOCAL_POSITION_NED through the bridge in lockstep becomes VoEstimate on
vo/estimate at the configured rate, stamped on the stack clock; ODOMETRY's body-frame
velocity and covariances are rotated into NED."""
from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from bridge.config import BridgeConfig
from bridge.fcu_estimate import MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_NED, FcuEstimateConfig, FcuEstimator
from bridge.link import mavlink
from bridge.mavlink_covariance import to_urt
from schemas.frames import from_euler
from schemas.messages import VoEstimate
from tests.bridge.lockstep_harness import lockstep_config, lockstep_sim_bridge

MS = 1_000_000


def _wire(msg):
    """The message as the bridge receives it: packed and parsed by pymavlink."""
    mav = mavlink.MAVLink(None, 1, 1)
    return mav.parse_buffer(msg.pack(mav))[0]


def test_the_sims_local_position_becomes_vo_estimates_at_the_configured_rate():
    cfg: BridgeConfig = msgspec.structs.replace(lockstep_config(), fcu_estimate=FcuEstimateConfig(
        enabled=True, rate_hz=50.0, position_sigma_m=0.2, velocity_sigma_mps=0.3))
    got: list[tuple[int, VoEstimate]] = []
    with lockstep_sim_bridge("px4", cfg) as (stack, sim, bridge):
        stack.tap(VoEstimate, lambda m: got.append((stack.now_ns(), m)))
        stack.run_for(1.0)
        got.clear()
        stack.run_for(2.0)
        p_true = tuple(float(x) for x in sim.physics.p)
    assert len(got) == 100                                               # 50 Hz for 2 s
    seqs = [m.frame_seq for _, m in got]
    assert seqs == list(range(seqs[0], seqs[0] + 100))
    assert all(m.source == "autopilot" and m.deadline_met for _, m in got)
    assert all(0 <= t - m.stamp_ns <= 5 * MS for t, m in got)            # sampled <= a physics step before
    last = got[-1][1]
    assert last.position_ned_m == pytest.approx(p_true, abs=0.01)
    c = np.array(last.covariance).reshape(6, 6)
    assert np.allclose(np.diag(c), [0.04] * 3 + [0.09] * 3) and c.sum() == pytest.approx(3 * 0.04 + 3 * 0.09)


def test_odometry_body_velocity_and_covariance_are_rotated_into_ned():
    stamps: list[tuple[int, int]] = []

    def stamp(remote: int, arrival: int) -> int:
        stamps.append((remote, arrival))
        return remote + 7 * MS

    est = FcuEstimator(FcuEstimateConfig(enabled=True, message="odometry", rate_hz=100.0), stamp)
    q = from_euler(0.0, 0.0, math.pi / 2)                                # heading east
    c_vel_body = np.diag([0.01, 0.04, 0.09, 0, 0, 0])
    c_pose = np.diag([0.1, 0.2, 0.3, 0.01, 0.01, 0.01])
    odo = mavlink.MAVLink_odometry_message(5_000_000, MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD, 1.0, 2.0, -3.0, list(q),
                                           1.0, 0.0, 0.5, 0, 0, 0, to_urt(c_pose), to_urt(c_vel_body), 0, 3, 100)
    v = est.decode(_wire(odo), arrival_ns=99 * MS)
    assert v is not None and stamps == [(5_000_000_000, 99 * MS)] and v.stamp_ns == 5_007 * MS
    assert v.position_ned_m == pytest.approx((1.0, 2.0, -3.0), abs=1e-6)
    assert v.velocity_ned_mps == pytest.approx((0.0, 1.0, 0.5), abs=1e-6)   # forward = east
    c = np.array(v.covariance).reshape(6, 6)
    assert np.diag(c) == pytest.approx([0.1, 0.2, 0.3, 0.04, 0.01, 0.09], abs=1e-6)   # x/y swapped by the yaw
    unknown = [math.nan] + [0.0] * 20
    odo2 = mavlink.MAVLink_odometry_message(5_100_000, MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_NED, 0, 0, 0, list(q),
                                            0, 0, 0, 0, 0, 0, unknown, unknown, 0, 3, 100)
    v2 = est.decode(_wire(odo2), arrival_ns=199 * MS)
    assert v2 is not None and np.diag(np.array(v2.covariance).reshape(6, 6)) == pytest.approx([0.01] * 6)
    bad = mavlink.MAVLink_odometry_message(5_200_000, 8, MAV_FRAME_BODY_FRD, 0, 0, 0, list(q), 0, 0, 0, 0, 0, 0,
                                           unknown, unknown, 0, 3, 100)           # MAV_FRAME_BODY_NED: refused
    assert est.decode(_wire(bad), arrival_ns=299 * MS) is None and est.dropped == 1
    assert (v.frame_seq, v2.frame_seq) == (1, 2)


def test_a_stack_without_a_camera_flies_the_hourglass_on_the_autopilots_estimate():
    """sim + bridge (fcu_estimate) + fusion + MPC in lockstep, no camera and no VO: armed,
    offboard, take-off to 1 m, then the reference (the hourglass, +-0.75 m north and east)."""
    from pathlib import Path

    from schemas.messages import GroundTruth, VehicleStatus
    from schemas.stack import ServiceSpec, StackConfig, load_toml_struct
    from services.runtime.lockstep import LockstepStack

    deploy = Path(__file__).resolve().parents[2] / "deploy"
    cfg = load_toml_struct(deploy / "bridge.toml", BridgeConfig)
    cfg = msgspec.structs.replace(
        cfg, fcu_estimate=FcuEstimateConfig(enabled=True, rate_hz=30.0, position_sigma_m=0.02, velocity_sigma_mps=0.05),
        failsafe=msgspec.structs.replace(cfg.failsafe, critical_services=["mpc", "fusion"]))
    services = [ServiceSpec(name="sim", command="sim", config=str(deploy / "sim-experiment.toml"),
                            args=["--personality", "px4", "--no-camera", "--mavlink", "inproc:ae-fcu"]),
                ServiceSpec(name="bridge", command="bridge", args=["--url", "inproc:ae-fcu"]),
                ServiceSpec(name="fusion", command="fusion", config=str(deploy / "fusion.toml")),
                ServiceSpec(name="mpc", command="mpc", config=str(deploy / "mpc.toml"), args=["run"])]
    truth: list[GroundTruth] = []
    status: list[VehicleStatus] = []
    with LockstepStack(StackConfig(vehicle="ae", clock="lockstep", services=services),
                       configs={"bridge": cfg}) as stack:
        stack.tap(GroundTruth, truth.append)
        stack.tap(VehicleStatus, status.append)
        stack.run_for(1.0)
        for service, verb in (("bridge", "arm"), ("bridge", "offboard"), ("mpc", "takeoff")):
            reply = stack.command(service, verb, timeout_s=10.0)
            assert reply is not None and reply.ok, (service, verb, reply)
        stack.run_for(4.0)
        started = stack.command("mpc", "start", timeout_s=10.0)
        assert started is not None and started.ok
        n0 = len(truth)
        stack.run_for(12.0)
        errors = stack.callback_errors()
    p = np.array([t.position_ned_m for t in truth[n0:]])
    assert errors == {"sim": 0, "bridge": 0, "fusion": 0, "mpc": 0}
    assert all(s.failsafe == "" for s in status) and status[-1].armed and status[-1].mode == "OFFBOARD"
    assert np.all(np.abs(p[:, 2] + 1.0) < 0.02)                          # 1 m up, held within 2 cm
    assert np.all(np.ptp(p[:, :2], axis=0) > 1.4)                        # the hourglass flown north and east
