"""The companion's estimate to the autopilot (issue 11 point 5, bridge/vision_out.py):
ODOMETRY built with the frames, body velocity and covariances each autopilot takes, and
streamed by the bridge from state/current at its rate, in lockstep against the scripted
peer (exact counts and instants)."""
from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from bridge.link import mavlink
from bridge.mavlink_covariance import from_urt
from bridge.vision_out import MAV_FRAME_BODY_FRD, MAV_FRAME_LOCAL_FRD, MAV_FRAME_LOCAL_NED, VisionOut, VisionOutConfig
from schemas.frames import from_euler
from schemas.messages import QUALITY_LOST, StateEstimate
from schemas.topics import topic_for
from tests.bridge.lockstep_harness import lockstep_bridge, lockstep_config

MS = 1_000_000
Q_EAST = from_euler(0.0, 0.0, math.pi / 2)


def _est(t_ns: int, quality: int = 0) -> StateEstimate:
    c = np.diag([0.01, 0.02, 0.03, 0.04, 0.09, 0.16])
    return StateEstimate(stamp_ns=t_ns, position_ned_m=(1.0, 2.0, -1.5), velocity_ned_mps=(0.0, 1.0, 0.0),
                         covariance=[float(x) for x in c.ravel()], kind="current", quality=quality)


def test_odometry_for_px4_and_ardupilot_frames_body_velocity_covariances():
    vo = VisionOut(VisionOutConfig(enabled=True, rate_hz=50.0), mavlink)
    px4 = vo.build(_est(1_000 * MS), Q_EAST, "px4")
    assert px4 is not None
    assert (px4.frame_id, px4.child_frame_id, px4.time_usec) == (MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD, 1_000_000)
    assert (px4.x, px4.y, px4.z) == (1.0, 2.0, -1.5)
    assert (px4.vx, px4.vy, px4.vz) == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)   # east = forward at yaw 90
    assert all(math.isnan(c) for c in px4.q)                                       # no attitude from the stack
    pose, vel = from_urt(px4.pose_covariance), from_urt(px4.velocity_covariance)
    assert np.diag(pose)[:3] == pytest.approx([0.01, 0.02, 0.03]) and all(np.isnan(np.diag(pose)[3:]))
    assert np.diag(vel)[:3] == pytest.approx([0.09, 0.04, 0.16], abs=1e-9)        # rotated into the body frame
    assert vo.build(_est(1_010 * MS), Q_EAST, "px4") is None                       # 50 Hz: due at 1020 ms
    ap = vo.build(_est(1_020 * MS), Q_EAST, "ardupilot")
    assert ap is not None
    assert ap.frame_id == MAV_FRAME_LOCAL_FRD and list(ap.q) == pytest.approx(list(Q_EAST))
    assert np.diag(from_urt(ap.pose_covariance))[3:] == pytest.approx([0.05 ** 2] * 3)
    assert vo.build(_est(1_040 * MS, QUALITY_LOST), Q_EAST, "px4") is None
    after = vo.build(_est(1_060 * MS), Q_EAST, "px4")
    assert after is not None
    assert after.reset_counter == ap.reset_counter + 1                             # a re-initialisation
    assert vo.build(_est(1_080 * MS), None, "px4") is None and vo.skipped == 2     # no attitude yet


def test_vision_position_estimate_variant():
    vo = VisionOut(VisionOutConfig(enabled=True, message="vision_position_estimate"), mavlink)
    m = vo.build(_est(2_000 * MS), Q_EAST, "ardupilot")
    assert m is not None
    assert m.get_type() == "VISION_POSITION_ESTIMATE" and m.usec == 2_000_000
    assert (m.x, m.y, m.z, m.yaw) == pytest.approx((1.0, 2.0, -1.5, math.pi / 2))


def test_the_bridge_streams_odometry_at_its_rate_from_state_current():
    cfg = msgspec.structs.replace(lockstep_config(), vision_out=VisionOutConfig(enabled=True, rate_hz=30.0))
    with lockstep_bridge(cfg) as h:
        h.peer.send(mavlink.MAVLink_attitude_quaternion_message(1000, *Q_EAST, 0, 0, 0))
        pub = h.stack.bus.publisher(topic_for("state/current"))
        h.run_for(0.01)
        t0 = h.now_ns()
        for k in range(100):                                            # the fused state at 100 Hz for 1 s
            h.stack.run_until(t0 + k * 10 * MS)
            pub.put(_est(h.now_ns()))
        h.run_for(0.01)
        odo = [(t, m) for t, m in h.peer.messages("ODOMETRY") if t >= t0]
    assert len(odo) == 30                                               # 30 Hz out of 100 Hz in
    assert all(m.time_usec * 1000 == t for t, m in odo)                 # sent at once, stamped with the estimate
    gaps = {b[0] - a[0] for a, b in zip(odo, odo[1:], strict=False)}
    assert gaps == {30 * MS, 40 * MS}                                   # the average kept: never below 30 Hz
