"""The level hover brakes (issue 10: 0.55 m of drift kept by the old level hover), against the
sim's PX4 autopilot in lockstep: the vehicle flies north at about 0.6 m/s at 1 m, the producer
dies (dead:mpc), the safe mode is held off (safe_mode_after_s 5 s) so the bridge's own level
hover acts alone. With the brake (bridge/brake.py, k = 1.5 /s, fed by a motion-capture-like
state/estimate) the drift stops within |v| / k; without it (brake_gain_per_s 0) it goes on."""
from __future__ import annotations

import math
from typing import Any

import msgspec

from schemas.messages import AttitudeSetpoint, StateEstimate
from tests.bridge.lockstep_harness import MS, lockstep_config, lockstep_sim_bridge


def _height(sim: Any) -> float:
    return sim.physics.ground_d_m - sim.state().position_ned_m[2]


def _drift_after_failsafe(brake_gain_per_s: float) -> tuple[float, float, float]:
    """(speed at the failsafe, horizontal speed 2 s later, distance flown in those 2 s) [m/s, m/s, m]."""
    cfg = lockstep_config(critical_services=["mpc"], stale_after_s=5.0, safe_mode_after_s=5.0)
    fs = msgspec.structs.replace(cfg.failsafe, brake_gain_per_s=brake_gain_per_s)
    cfg = msgspec.structs.replace(cfg, failsafe=fs)
    with lockstep_sim_bridge("px4", cfg) as (stack, sim, bridge):
        token = stack.bus.declare_alive("mpc")
        for verb in ("offboard", "arm"):
            r = stack.command("bridge", verb)
            assert r is not None and r.ok, r
        pub, est = stack.bus.publisher(AttitudeSetpoint), stack.bus.publisher(StateEstimate)

        def step(k: int, pitch: float) -> None:
            t = sim.truth()
            est.put(StateEstimate(stamp_ns=t.stamp_ns, position_ned_m=t.position_ned_m,
                                  velocity_ned_mps=t.velocity_ned_mps, covariance=[0.0] * 36, frame_seq=k))
            a = max(-3.0, min(3.0, 2.0 * (1.0 - _height(sim)) + 2.0 * t.velocity_ned_mps[2]))   # PD height hold
            pub.put(AttitudeSetpoint(roll_rad=0.0, pitch_rad=pitch, thrust_accel_mps2=a,
                                     apply_at_ns=stack.now_ns() + 10 * MS, frame_seq=k))
            stack.run_for(0.02)
        k = 0
        for pitch, seconds in ((0.0, 3.0), (-0.08, 1.0), (0.0, 0.5)):          # climb, lean north, coast
            for _ in range(int(seconds * 50)):
                k += 1
                step(k, pitch)
        v0 = math.hypot(*sim.truth().velocity_ned_mps[:2])
        p0 = sim.truth().position_ned_m
        token.undeclare()
        for _ in range(100):                                                    # 2 s: the estimate goes on
            t = sim.truth()
            k += 1
            est.put(StateEstimate(stamp_ns=t.stamp_ns, position_ned_m=t.position_ned_m,
                                  velocity_ned_mps=t.velocity_ned_mps, covariance=[0.0] * 36, frame_seq=k))
            stack.run_for(0.02)
        assert bridge.failsafe.reason == "dead:mpc" and sim.autopilot.mode.name == "OFFBOARD"
        t = sim.truth()
        return v0, math.hypot(*t.velocity_ned_mps[:2]), math.hypot(t.position_ned_m[0] - p0[0],
                                                                   t.position_ned_m[1] - p0[1])


def test_the_level_hover_brakes_the_drift_and_without_the_brake_it_goes_on():
    v0, v2, d2 = _drift_after_failsafe(1.5)
    assert v0 > 0.4
    assert v2 < 0.1 * v0 and d2 < v0 / 1.5 + 0.05                 # stopped within |v| / k (+ the tilt's lag)
    u0, u2, e2 = _drift_after_failsafe(0.0)
    assert u0 > 0.4 and u2 > 0.5 * u0 and e2 > 2.0 * d2          # no brake: the drift goes on
