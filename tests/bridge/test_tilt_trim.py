"""The attitude trim learned in flight (bridge/tilt_trim.py): a vehicle that accelerates
sideways at a constant d beyond what its setpoints ask (its autopilot's level is off, or a
steady wind) has d learned, bounded, cancelled by the mapper's tilt, and reported in
fcu/status; against the sim's PX4 autopilot in lockstep a PD position hold in a steady wind
then settles on its target instead of the offset d / kp it keeps without the trim."""
from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from bridge.config import SetpointConfig
from bridge.learning import InFlightLearning
from bridge.setpoint_map import SetpointMapper
from bridge.tilt_trim import max_trim_tilt_rad, nominal_accel_ned, tilt_for_accel, trim_tilt
from schemas.messages import AttitudeSetpoint, StateEstimate, VehicleStatus
from tests.bridge.lockstep_harness import DEPLOY, MS, lockstep_config, lockstep_sim_bridge

G = 9.80665


def test_tilt_for_accel_inverts_the_nominal_acceleration_at_any_yaw():
    rng = np.random.default_rng(3)
    for _ in range(200):
        a_n, a_e, yaw, a_up = rng.uniform(-4, 4), rng.uniform(-4, 4), rng.uniform(-math.pi, math.pi), rng.uniform(-3, 3)
        roll, pitch = tilt_for_accel(a_n, a_e, yaw, G + a_up)
        assert nominal_accel_ned(roll, pitch, yaw, a_up, G) == pytest.approx([a_n, a_e, -a_up], abs=1e-12)
    assert nominal_accel_ned(0.0, 0.1, 0.0, 0.0, G)[0] == pytest.approx(-G * math.tan(0.1))   # nose up: north -
    assert nominal_accel_ned(0.1, 0.0, 0.0, 0.0, G)[1] == pytest.approx(G * math.tan(0.1))    # right down: east +
    assert trim_tilt(np.array([0.2, 0.0]), 0.0, 0.0, G) == pytest.approx((0.0, math.atan(0.2 / G)))
    assert trim_tilt(np.array([0.3, 0.0]), 0.0, -9.0, G)[1] == pytest.approx(max_trim_tilt_rad(0.3, G))   # G floored


def _fly_level(d_ne: np.ndarray, seconds: float, cfg: SetpointConfig,
               yaw: float = 0.7) -> tuple[InFlightLearning, np.ndarray]:
    """A vehicle at 1 m asked for a level hover at ``yaw``: its NED acceleration is the sent
    setpoint's nominal one plus d; 50 Hz estimates. Returns the learning and the last velocity."""
    learn, mapper = InFlightLearning(cfg), SetpointMapper(cfg)
    v, t = np.zeros(3), 0
    for _ in range(int(seconds * 50)):
        mapper.trim_accel_ne = learn.trim.accel_ne_mps2
        sent = mapper.map(0.0, 0.0, 0.0, yaw)
        learn.commanded(t, sent)
        a = nominal_accel_ned(sent.roll_rad, sent.pitch_rad, sent.yaw_rad, 0.0, G)
        t += 20 * MS
        v_prev, v = v, v + (a + np.array([d_ne[0], d_ne[1], 0.0])) * 0.02
        learn.on_estimate(StateEstimate(stamp_ns=t, position_ned_m=(0.0, 0.0, -1.0), velocity_ned_mps=tuple(v),
                                        covariance=[0.0] * 36))
    return learn, v - v_prev


def test_a_constant_sideways_acceleration_is_learned_exactly_and_cancelled():
    cfg = SetpointConfig(trim_learn_gain_per_s=0.5, trim_learn_max_mps2=0.3)
    d = np.array([0.02, -0.05])                                                  # m/s^2: about 0.3 deg of trim
    learn, dv_last = _fly_level(d, 30.0, cfg)
    assert learn.trim.accel_ne_mps2 == pytest.approx(d, abs=1e-6)
    assert learn.trim.updates == 30 * 50 - 2                                    # the first two intervals start the gate
    assert np.abs(dv_last[:2] / 0.02).max() < 1e-5                               # the vehicle no longer accelerates
    big, _ = _fly_level(np.array([0.0, 0.8]), 30.0, cfg)                          # beyond the bound
    assert float(np.hypot(*big.trim.accel_ne_mps2)) == pytest.approx(0.3)
    assert big.trim.accel_ne_mps2[1] > 0.29
    off, _ = _fly_level(d, 5.0, msgspec.structs.replace(cfg, trim_learn_gain_per_s=0.0))
    assert not off.trim.accel_ne_mps2.any() and off.trim.updates == 0


def test_the_trim_is_added_before_the_clamp_and_not_counted_as_clamping():
    cfg = SetpointConfig(max_tilt_rad=0.2)
    mapper = SetpointMapper(cfg)
    mapper.trim_accel_ne = np.array([0.3, 0.0])                                 # cancel 0.3 m/s^2 north: nose down
    ms = mapper.map(0.0, 0.0, 0.0, 0.0)
    assert ms.pitch_rad == pytest.approx(math.atan(0.3 / G)) and ms.roll_rad == pytest.approx(0.0, abs=1e-15)
    assert mapper.clamped == 0
    assert mapper.map(0.0, 0.195, 0.0, 0.0).pitch_rad == 0.2 and mapper.clamped == 1
    assert mapper.level_hover(0.0).pitch_rad == pytest.approx(math.atan(0.3 / G))   # level = the true level


def _hold_in_wind(tmp_path: Path, trim_gain_per_s: float, seconds: float = 40.0) -> tuple[float, VehicleStatus]:
    """The sim's PX4 vehicle in a steady 3 m/s north wind, a PD position hold at (0, 0, -1 m)
    on the truth as producer; the mean north position over the last 5 s and the last fcu/status."""
    vehicle = tmp_path / "vehicle.toml"
    text = (DEPLOY / "vehicles" / "hexrotor.toml").read_text()
    assert "mean_ned_mps = [0.0, 0.0, 0.0]" in text
    vehicle.write_text(text.replace("mean_ned_mps = [0.0, 0.0, 0.0]", "mean_ned_mps = [3.0, 0.0, 0.0]"))
    sim_cfg = tmp_path / "sim.toml"
    sim_cfg.write_text((DEPLOY / "sim-experiment.toml").read_text() + f'\nvehicle_file = "{vehicle}"\n')
    sp = SetpointConfig(trim_learn_gain_per_s=trim_gain_per_s, hover_thrust_from_autopilot=True)
    cfg = msgspec.structs.replace(lockstep_config(stale_after_s=5.0), setpoint=sp)
    kp, kd = 1.0, 1.8                                                            # [1/s^2], [1/s]
    with lockstep_sim_bridge("px4", cfg, sim_config=str(sim_cfg)) as (stack, sim, bridge):
        status: list[VehicleStatus] = []
        stack.tap(VehicleStatus, status.append)
        stack.bus.declare_alive("mpc")
        for verb in ("offboard", "arm"):
            r = stack.command("bridge", verb)
            assert r is not None and r.ok, r
        pub, est = stack.bus.publisher(AttitudeSetpoint), stack.bus.publisher(StateEstimate)
        north: list[float] = []
        for k in range(1, int(seconds * 50)):
            truth = sim.truth()
            p, v = np.array(truth.position_ned_m), np.array(truth.velocity_ned_mps)
            est.put(StateEstimate(stamp_ns=truth.stamp_ns, position_ned_m=truth.position_ned_m,
                                  velocity_ned_mps=truth.velocity_ned_mps, covariance=[0.0] * 36, frame_seq=k))
            a = -kp * (p - np.array([0.0, 0.0, -1.0 + sim.physics.ground_d_m])) - kd * v
            roll, pitch = tilt_for_accel(float(a[0]), float(a[1]), 0.0, G)
            pub.put(AttitudeSetpoint(roll_rad=roll, pitch_rad=pitch, thrust_accel_mps2=float(np.clip(-a[2], -3, 3)),
                                     apply_at_ns=stack.now_ns() + 10 * MS, frame_seq=k))
            stack.run_for(0.02)
            north.append(float(p[0]))
        return float(np.mean(north[-250:])), status[-1]


def test_a_pd_hold_in_a_steady_wind_settles_on_its_target_with_the_trim(tmp_path: Path):
    off_m, st_off = _hold_in_wind(tmp_path, 0.0)
    on_m, st_on = _hold_in_wind(tmp_path, 0.3)
    assert off_m > 0.05, off_m                                                   # drag pushes it north: d = kp * offset
    assert st_off.trim_accel_ne_mps2 == (0.0, 0.0)
    assert abs(on_m) < 0.15 * off_m, (on_m, off_m)
    assert st_on.trim_accel_ne_mps2[0] == pytest.approx(1.0 * off_m, rel=0.15)  # the learned d is the drag's


def test_the_trim_is_not_learned_in_a_manoeuvre():
    """While the asked acceleration changes faster than trim_learn_max_jerk_mps3 (a manoeuvre:
    the residual is then the attitude loop's lag) nothing is learned; held steady, it is."""
    cfg = SetpointConfig(trim_learn_gain_per_s=0.5, trim_learn_max_jerk_mps3=0.3)
    learn, mapper = InFlightLearning(cfg), SetpointMapper(cfg)
    v, t = np.zeros(3), 0
    for k in range(300):
        a_asked = min(0.02 * k, 2.0) if k < 100 else 2.0                         # 1 m/s^3 for 2 s, then held
        sent = mapper.map(*tilt_for_accel(a_asked, 0.0, 0.0, G), 0.0, 0.0)
        learn.commanded(t, sent)
        t += 20 * MS
        v = v + np.array([a_asked - 0.2, 0.0, 0.0]) * 0.02                       # 0.2 m/s^2 short of it
        learn.on_estimate(StateEstimate(stamp_ns=t, position_ned_m=(0.0, 0.0, -1.0), velocity_ned_mps=tuple(v),
                                        covariance=[0.0] * 36))
        if k == 25:                                                              # the gate's low-pass has caught up
            at_25 = (learn.trim.updates, learn.trim.accel_ne_mps2.copy())
        if k == 99:
            assert learn.trim.updates == at_25[0] and np.array_equal(learn.trim.accel_ne_mps2, at_25[1])
    assert learn.trim.updates > 150 and learn.trim.accel_ne_mps2[0] < -0.15     # steady: learned
    assert learn.hover.updates == 299                                            # the hover thrust learns throughout
