"""Physics and inner-loop behaviour of the hexrotor (the issue's physics must-shows)."""
from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from schemas.frames import from_euler
from services.sim.attitude_control import AttitudeController
from services.sim.physics import HexrotorPhysics
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import GRAVITY_MPS2, VehicleConfig, WindConfig, load_vehicle
from tests.sim.hover_client import hold_command


def _no_drag() -> VehicleConfig:
    v = VehicleConfig()
    af = msgspec.structs.replace(v.airframe, drag_linear_nspm=0.0, drag_quadratic_ns2pm2=0.0,
                                 angular_drag_nmspr=0.0)
    return msgspec.structs.replace(v, airframe=af)


def _airborne(v: VehicleConfig, altitude_m: float):
    """Physics + attitude loop at altitude, rotors already at hover speed."""
    ctrl = AttitudeController(v.attitude, v.airframe)
    hover = v.airframe.hover_thrust()
    cmds, _, _ = ctrl.mixer.mix(hover * 6 * v.airframe.rotor_thrust_max_n, (0.0, 0.0, 0.0))
    phys = HexrotorPhysics(v.airframe)
    phys.reset((0.0, 0.0, -altitude_m), rotor_cmd=cmds)
    return phys, ctrl, hover, cmds


def _fly(phys, ctrl, q_sp, thrust, seconds, v, cmds):
    dt_p = 1.0 / v.physics_rate_hz
    n_sub = int(round(v.physics_rate_hz / v.control_rate_hz))
    for i in range(int(round(seconds * v.physics_rate_hz))):
        if i % n_sub == 0:
            cmds = ctrl.update(phys.q, phys.w, q_sp, thrust, dt_p * n_sub)
        phys.step(dt_p, cmds)
    return cmds


def test_vehicle_file_loads_and_matches_defaults():
    v = load_vehicle()
    assert v == VehicleConfig()
    assert 1.4 <= v.airframe.mass_kg <= 1.6
    assert 0.3 < v.airframe.hover_thrust() < 0.7


def test_hover_thrust_holds_altitude_open_loop():
    v = VehicleConfig()
    phys, ctrl, hover, cmds = _airborne(v, 2.0)
    _fly(phys, ctrl, (1.0, 0.0, 0.0, 0.0), hover, 10.0, v, cmds)
    assert abs(phys.p[2] + 2.0) < 1e-3          # < 1 mm drift in 10 s at exact hover thrust
    assert math.hypot(phys.v[0], phys.v[1]) < 1e-6


def test_roll_step_gives_g_tan_roll_lateral_acceleration():
    v = _no_drag()
    phys, ctrl, hover, cmds = _airborne(v, 5.0)
    roll = math.radians(10.0)
    q_sp = from_euler(roll, 0.0, 0.0)
    cmds = _fly(phys, ctrl, q_sp, hover / math.cos(roll), 0.5, v, cmds)  # settle the attitude
    v0 = phys.v
    _fly(phys, ctrl, q_sp, hover / math.cos(roll), 1.0, v, cmds)
    a = [(b - a) / 1.0 for a, b in zip(v0, phys.v, strict=False)]
    assert a[1] == pytest.approx(GRAVITY_MPS2 * math.tan(roll), rel=0.02)  # +roll -> +east (FRD/NED)
    assert abs(a[0]) < 0.02 and abs(a[2]) < 0.02


def test_motor_lag_is_first_order_with_configured_time_constant():
    v = VehicleConfig()
    phys = HexrotorPhysics(v.airframe)
    tau = v.airframe.motor_time_constant_s
    dt = 0.002
    for _ in range(int(round(tau / dt))):
        phys.step(dt, [1.0] * 6)
    frac = phys.omega[0] / v.airframe.rotor_speed_max_radps
    assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=0.01)


def test_rotor_saturation_clips_commands():
    v = VehicleConfig()
    phys = HexrotorPhysics(v.airframe)
    for _ in range(500):
        phys.step(0.002, [5.0, -1.0, float("nan"), 1.0, 1.0, 1.0])
    thrusts = phys.rotor_thrusts_n()
    assert thrusts[0] == pytest.approx(v.airframe.rotor_thrust_max_n, rel=1e-6)
    assert thrusts[1] == 0.0 and thrusts[2] == 0.0


def test_vehicle_rests_on_ground_and_cannot_go_below_it():
    v = VehicleConfig()
    phys = HexrotorPhysics(v.airframe)
    phys.reset((0.0, 0.0, -1.0))
    for _ in range(1000):                        # 2 s: fall 1 m with rotors off
        phys.step(0.002, [0.0] * 6)
    st = phys.state(0)
    assert st.position_ned_m[2] == 0.0 and st.on_ground
    assert st.velocity_ned_mps == (0.0, 0.0, 0.0)
    assert st.specific_force_body_mps2[2] == pytest.approx(-GRAVITY_MPS2)


@pytest.mark.slow
def test_ten_minutes_of_flight_keep_quaternion_unit_and_energy_bounded():
    wind = WindConfig(mean_ned_mps=(1.0, 0.5, 0.0), gust_std_mps=0.8, gust_time_constant_s=2.0)
    v = msgspec.structs.replace(VehicleConfig(), wind=wind)
    sim = Simulator(v, SimOptions(camera_enabled=False, seed=3))
    sim.start_offboard()
    target = (0.0, 0.0, -1.0)
    hover = sim.autopilot.hover_thrust
    max_norm_err = max_energy = 0.0
    t_start = sim.now_ns
    for _ in range(int(600 / 0.05)):
        t = sim.truth()
        r, p, thr = hold_command(t.position_ned_m, t.velocity_ned_mps, target, hover)
        sim.step_to(sim.now_ns + 24_000_000)          # the setpoint acts 24 ms after its sample
        sim.set_attitude_target(r, p, 0.0, thr)
        sim.step_to(sim.now_ns + 26_000_000)
        max_norm_err = max(max_norm_err, abs(math.sqrt(sum(c * c for c in sim.physics.q)) - 1.0))
        max_energy = max(max_energy, sim.physics.energy_j())
    sim.drain_imu()
    assert sim.now_ns == t_start + 600_000_000_000     # lockstep lands exactly where asked
    assert max_norm_err < 1e-12
    # 1 m up at 1.5 kg is ~14.7 J; a held hover in gusts stays within a few J of it
    assert max_energy < 14.7 + 10.0
    assert np.all(np.isfinite(sim.physics.p)) and abs(sim.physics.p[2] + 1.0) < 0.3
    assert sim.autopilot.mode.name == "OFFBOARD"
