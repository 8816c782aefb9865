"""Thrust done right (issue 11 point 6): the tilt compensated exactly once per firmware, and
the hover thrust learned in flight (bridge/hover_thrust.py), reported in fcu/status.

- PX4 (offboard attitude: normalised collective thrust, no tilt compensation by PX4): the
  bridge divides by cos(roll) cos(pitch).
- ArduCopter, GUID_OPTIONS bit 3, ATC_ANGLE_BOOST 1 (its default; set_throttle_out(...,
  apply_angle_boost=true) divides by the cosine itself): the bridge does not; with
  ATC_ANGLE_BOOST 0 configured (ardupilot_angle_boost = false), it does.
- ArduCopter's climb-rate default: 0.5 = hold, unchanged by tilt.
The learner against the sim's PX4 autopilot in lockstep: MPC_THR_HOVER 6 % off, a
motion-capture-like estimate (the sim's truth on state/estimate at 50 Hz), a PD height hold
as the producer: the hover thrust in fcu/status converges to the vehicle's true one."""
from __future__ import annotations

import math
from typing import Any

import msgspec
import pytest

from bridge.config import SetpointConfig
from bridge.learning import InFlightLearning
from bridge.setpoint_map import MavSetpoint, SetpointMapper
from schemas.messages import AttitudeSetpoint, StateEstimate, VehicleStatus
from services.sim.simulator import SimOptions, Simulator
from tests.bridge.lockstep_harness import MS, lockstep_config, lockstep_sim_bridge

G = 9.80665


def test_tilt_is_compensated_exactly_once_per_autopilot():
    cfg = SetpointConfig(hover_thrust=0.4, ardupilot_thrust="thrust")
    r, p, a = 0.3, -0.2, 1.0
    base = 0.4 * (G + a) / G
    px4 = SetpointMapper.for_autopilot(cfg, "px4").map(r, p, a)
    assert px4.thrust == pytest.approx(base / (math.cos(r) * math.cos(p)), rel=1e-12)
    boost = SetpointMapper.for_autopilot(cfg, "ardupilot").map(r, p, a)          # ATC_ANGLE_BOOST 1
    assert boost.thrust == pytest.approx(base, rel=1e-12)
    no_boost = SetpointMapper.for_autopilot(msgspec.structs.replace(cfg, ardupilot_angle_boost=False), "ardupilot")
    assert no_boost.map(r, p, a).thrust == pytest.approx(px4.thrust, rel=1e-12)
    climb = SetpointMapper.for_autopilot(msgspec.structs.replace(cfg, ardupilot_thrust="climb_rate"), "ardupilot")
    assert climb.map(r, p, 0.0).thrust == 0.5 and climb.hover(r, p, 0.0).thrust == 0.5
    assert SetpointMapper.for_autopilot(cfg, "px4").hover(r, p, 0.0).thrust == pytest.approx(
        0.4 / (math.cos(r) * math.cos(p)), rel=1e-12)                            # the brake's tilt, compensated


def _sent(a_cmd: float | None) -> MavSetpoint | None:
    return None if a_cmd is None else MavSetpoint(q_wxyz=(1.0, 0.0, 0.0, 0.0), thrust=0.5, thrust_accel_mps2=a_cmd)


def _plant_estimates(learner: InFlightLearning, true_scale: float, seconds: float, a_cmd: float = 0.0) -> None:
    """A vehicle whose thrust balances g at true_scale x the parameter, fed 50 Hz estimates."""
    v_down, t = 0.0, 0
    learner.commanded(0, _sent(a_cmd))
    for _ in range(int(seconds * 50)):
        a_up = (learner.hover.scale / true_scale) * (G + a_cmd) - G             # the thrust the mapper sends
        t += 20 * MS
        v_down -= a_up * 0.02
        learner.commanded(t, _sent(a_cmd))
        learner.on_estimate(StateEstimate(stamp_ns=t, position_ned_m=(0.0, 0.0, -1.0),
                                          velocity_ned_mps=(0.0, 0.0, v_down), covariance=[0.0] * 36))


def test_hover_learner_converges_to_the_true_scale_and_stays_bounded():
    cfg = SetpointConfig(hover_learn_gain_per_s=0.5, hover_learn_max_fraction=0.15)
    near = InFlightLearning(cfg)
    _plant_estimates(near, 0.369 / 0.390, 20.0)                                 # the hexa of issue 11
    assert near.hover.scale == pytest.approx(0.369 / 0.390, rel=1e-3)
    far = InFlightLearning(cfg)
    _plant_estimates(far, 0.6, 30.0, a_cmd=0.5)
    assert far.hover.scale == pytest.approx(0.85)                                # held to 1 - 15 %
    low = InFlightLearning(cfg)
    low.commanded(0, _sent(0.0))
    for k in range(1, 50):                                                       # below 0.3 m: ground contact
        low.on_estimate(StateEstimate(stamp_ns=k * 20 * MS, position_ned_m=(0.0, 0.0, -0.1),
                                      velocity_ned_mps=(0.0, 0.0, 0.01 * k), covariance=[0.0] * 36))
    assert low.hover.scale == 1.0 and low.hover.updates == 0
    other = InFlightLearning(cfg)
    other.commanded(0, None)                                                     # not the MPC's: skipped
    for k in range(1, 20):
        other.on_estimate(StateEstimate(stamp_ns=k * 20 * MS, position_ned_m=(0.0, 0.0, -1.0),
                                        velocity_ned_mps=(0.0, 0.0, 0.05 * k), covariance=[0.0] * 36))
    assert other.hover.updates == 0 and other.trim.updates == 0


def _height(sim: Any) -> float:
    return sim.physics.ground_d_m - sim.state().position_ned_m[2]


def test_hover_thrust_is_learned_in_flight_against_the_sim_and_reported():
    true_hover = Simulator(options=SimOptions(personality="px4", camera_enabled=False)).autopilot.hover_thrust
    cfg = lockstep_config(stale_after_s=5.0)                      # the "parameter" 6 % high, from the config
    sp = SetpointConfig(hover_learn_gain_per_s=0.5, hover_thrust=true_hover * 1.06, hover_thrust_from_autopilot=False)
    cfg = msgspec.structs.replace(cfg, setpoint=sp)
    with lockstep_sim_bridge("px4", cfg) as (stack, sim, bridge):
        status: list[VehicleStatus] = []
        stack.tap(VehicleStatus, status.append)
        assert bridge.fcu.mapper.hover_thrust == pytest.approx(true_hover * 1.06)
        stack.bus.declare_alive("mpc")
        for verb in ("offboard", "arm"):
            r = stack.command("bridge", verb)
            assert r is not None and r.ok, r
        pub, est = stack.bus.publisher(AttitudeSetpoint), stack.bus.publisher(StateEstimate)
        for k in range(1, 25 * 50):                                              # 25 s at 50 Hz
            truth = sim.truth()
            est.put(StateEstimate(stamp_ns=truth.stamp_ns, position_ned_m=truth.position_ned_m,
                                  velocity_ned_mps=truth.velocity_ned_mps, covariance=[0.0] * 36, frame_seq=k))
            up_v = -truth.velocity_ned_mps[2]
            a = max(-3.0, min(3.0, 2.0 * (1.0 - _height(sim)) - 2.0 * up_v))   # PD height hold at 1 m
            pub.put(AttitudeSetpoint(roll_rad=0.0, pitch_rad=0.0, thrust_accel_mps2=a,
                                     apply_at_ns=stack.now_ns() + 10 * MS, frame_seq=k))
            stack.run_for(0.02)
        assert _height(sim) == pytest.approx(1.0, abs=0.1)
        assert bridge.learner.hover.updates > 500
        assert status[-1].hover_thrust == pytest.approx(true_hover, rel=0.002)   # 6 % off -> within 0.2 %
