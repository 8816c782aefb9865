"""6-DOF rigid-body hexrotor: rotors with first-order lag and saturation, gravity, linear
plus quadratic drag relative to the wind, rotational damping, and ground contact.

Equations (NED world, FRD body, q body->world):
    p' = v
    v' = g e_z + ( R(q) (0, 0, -sum T_i) + F_drag(v - v_wind) ) / m
    q' = 1/2 q (x) (0, omega)
    omega' = J^-1 ( tau - omega x J omega - c_w omega )
with T_i = k_T omega_i^2, tau = sum r_i x (0, 0, -T_i) + (0, 0, s_i k_M T_i). Rotor speeds
follow omega_i' = (u_i omega_max - omega_i) / tau_m, integrated exactly over a step (zero-
order-hold command); the rigid body is integrated with classical RK4 at the fixed step
(>= 500 Hz) on plain floats (numpy on 13-element arrays would cost more than the math).
The ground is the plane z = ground_d_m: the vehicle cannot go below it, and on touching
it with downward speed it stops (no bounce) and levels.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import msgspec

from schemas.frames import level_with_yaw, qnormalize, rotate_inverse, yaw_of
from services.sim.vehicle import GRAVITY_MPS2, AirframeConfig

V3 = tuple[float, float, float]

#: spin direction s_i of rotor i (reaction yaw torque sign), alternating around the hex
ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)


def rotor_positions(arm_length_m: float) -> list[tuple[float, float]]:
    """(x, y) of the six rotor hubs in body FRD [m]: hex X, at 30 + 60 k deg from forward."""
    out = []
    for k in range(6):
        a = math.radians(30.0 + 60.0 * k)
        out.append((arm_length_m * math.cos(a), arm_length_m * math.sin(a)))
    return out


def _quat(q) -> tuple[float, float, float, float]:
    w, x, y, z = (float(c) for c in q)
    return (w, x, y, z)


def _stage(s: Sequence[float], c: float, k: Sequence[float]) -> tuple[float, ...]:
    """s + c k on the 10 floats (v, q, omega) of an RK4 stage (unrolled: a comprehension
    over zip costs more than the arithmetic)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = s
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = k
    return (a0 + c * b0, a1 + c * b1, a2 + c * b2, a3 + c * b3, a4 + c * b4,
            a5 + c * b5, a6 + c * b6, a7 + c * b7, a8 + c * b8, a9 + c * b9)


class BodyState(msgspec.Struct, frozen=True, kw_only=True):
    """True state of the vehicle at ``t_ns`` (the input of every sensor model).

    position_ned_m [m], velocity_ned_mps [m/s], q_wxyz (body FRD -> NED), rates_radps
    (body) [rad/s], specific_force_body_mps2: (sum of non-gravity forces)/m in body
    [m/s^2] (what an ideal accelerometer reads), on_ground: resting on the ground plane.
    height_agl_m: height of the body origin above the ground plane [m].
    """

    t_ns: int
    position_ned_m: V3
    velocity_ned_mps: V3
    q_wxyz: tuple[float, float, float, float]
    rates_radps: V3
    specific_force_body_mps2: V3
    on_ground: bool
    height_agl_m: float


class HexrotorPhysics:
    """The plant. ``step(dt_s, motor_cmd, wind_ned_mps)`` advances one fixed step.

    motor_cmd: six commands in [0, 1] (clipped: rotor saturation). The state lives in
    plain float attributes (p, v, q, w, omega); ``state(t_ns)`` snapshots it.
    """

    def __init__(self, cfg: AirframeConfig, ground_d_m: float = 0.0) -> None:
        self.cfg = cfg
        self.ground_d_m = ground_d_m
        self._kt = cfg.rotor_thrust_max_n / cfg.rotor_speed_max_radps ** 2
        self._rotors = rotor_positions(cfg.arm_length_m)
        #: (x, y, s_i k_M) of each rotor: thrust -> roll/pitch arm and reaction yaw moment
        self._geometry = [(x, y, s * cfg.yaw_moment_per_thrust_m) for (x, y), s in zip(self._rotors, ROTOR_SPIN,
                                                                                        strict=True)]
        self._jx, self._jy, self._jz = jx, jy, jz = cfg.inertia_kgm2
        self._jzy, self._jxz, self._jyx = jz - jy, jx - jz, jy - jx   # gyroscopic terms of omega x J omega
        self._m, self._cw = cfg.mass_kg, cfg.angular_drag_nmspr
        self._kd_lin, self._kd_quad = cfg.drag_linear_nspm, cfg.drag_quadratic_ns2pm2
        self.reset()

    def reset(self, position_ned_m: V3 = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
              velocity_ned_mps: V3 = (0.0, 0.0, 0.0), q_wxyz=None, rotor_cmd=None) -> None:
        """Place the vehicle (default: at rest on the ground at the origin). rotor_cmd:
        six commands the rotors already spin at (steady state), default stopped."""
        px, py, pz = (float(x) for x in position_ned_m)
        self.p: V3 = (px, py, pz)
        if self.p[2] > self.ground_d_m:
            self.p = (self.p[0], self.p[1], self.ground_d_m)
        vx, vy, vz = (float(x) for x in velocity_ned_mps)
        self.v: V3 = (vx, vy, vz)
        self.q = qnormalize(_quat(q_wxyz)) if q_wxyz is not None else level_with_yaw(yaw_rad)
        self.w: V3 = (0.0, 0.0, 0.0)
        self.omega = [0.0] * 6 if rotor_cmd is None else [float(u) * self.cfg.rotor_speed_max_radps for u in rotor_cmd]
        self.on_ground = self.p[2] >= self.ground_d_m
        self._sf_body: V3 = rotate_inverse(self.q, (0.0, 0.0, -GRAVITY_MPS2)) if self.on_ground \
            else (0.0, 0.0, 0.0)

    # -- rotors -----------------------------------------------------------------------
    def _update_rotors(self, dt_s: float, motor_cmd) -> tuple[float, V3]:
        """Exact first-order lag of each rotor; returns (total thrust [N], body torque [N m])."""
        a = 1.0 - math.exp(-dt_s / self.cfg.motor_time_constant_s)
        wmax, kt = self.cfg.rotor_speed_max_radps, self._kt
        thrust = tx = ty = tz = 0.0
        omega = self.omega
        for i, (x, y, spin_km) in enumerate(self._geometry):
            u = motor_cmd[i]
            u = 0.0 if not (u > 0.0) else (1.0 if u > 1.0 else u)  # saturation; NaN -> 0
            o = omega[i] = omega[i] + (u * wmax - omega[i]) * a
            t_i = kt * o * o
            thrust += t_i
            tx -= y * t_i
            ty += x * t_i
            tz += spin_km * t_i
        return thrust, (tx, ty, tz)

    def rotor_thrusts_n(self) -> list[float]:
        return [self._kt * o * o for o in self.omega]

    # -- rigid body -------------------------------------------------------------------
    def _rates(self, s: Sequence[float], thrust: float, tau: V3, wind: V3) -> tuple[float, ...]:
        """(v', q', omega') of the module doc's equations at s = (v, q, omega); p' = v."""
        vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
        m = self._m
        # thrust along -z body: R(q) (0,0,-T) = -T * third column of R(q)
        fx = -thrust * 2.0 * (qx * qz + qw * qy)
        fy = -thrust * 2.0 * (qy * qz - qw * qx)
        fz = -thrust * (1.0 - 2.0 * (qx * qx + qy * qy))
        rx, ry, rz = vx - wind[0], vy - wind[1], vz - wind[2]
        sp = math.sqrt(rx * rx + ry * ry + rz * rz)
        kd = self._kd_lin + self._kd_quad * sp
        cw = self._cw
        return ((fx - kd * rx) / m, (fy - kd * ry) / m, (fz - kd * rz) / m + GRAVITY_MPS2,
                0.5 * (-qx * wx - qy * wy - qz * wz),
                0.5 * (qw * wx + qy * wz - qz * wy),
                0.5 * (qw * wy - qx * wz + qz * wx),
                0.5 * (qw * wz + qx * wy - qy * wx),
                (tau[0] - self._jzy * wy * wz - cw * wx) / self._jx,
                (tau[1] - self._jxz * wz * wx - cw * wy) / self._jy,
                (tau[2] - self._jyx * wx * wy - cw * wz) / self._jz)

    def step(self, dt_s: float, motor_cmd, wind_ned_mps: V3 = (0.0, 0.0, 0.0)) -> None:
        """Advance dt_s: rotors (exact lag), then RK4 on the rigid body, then contact.
        RK4 runs on (v, q, omega) with p' = v taken from each stage's v (the same floats
        as RK4 on the whole 13-state)."""
        thrust, tau = self._update_rotors(dt_s, motor_cmd)
        f, w = self._rates, wind_ned_mps
        h, hh = dt_s, 0.5 * dt_s
        s1 = (*self.v, *self.q, *self.w)
        k1 = f(s1, thrust, tau, w)
        s2 = _stage(s1, hh, k1)
        k2 = f(s2, thrust, tau, w)
        s3 = _stage(s1, hh, k2)
        k3 = f(s3, thrust, tau, w)
        s4 = _stage(s1, h, k3)
        k4 = f(s4, thrust, tau, w)
        h6 = h / 6.0
        px, py, pz = self.p
        self.p = (px + h6 * (s1[0] + 2.0 * s2[0] + 2.0 * s3[0] + s4[0]),
                  py + h6 * (s1[1] + 2.0 * s2[1] + 2.0 * s3[1] + s4[1]),
                  pz + h6 * (s1[2] + 2.0 * s2[2] + 2.0 * s3[2] + s4[2]))
        s = [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(s1, k1, k2, k3, k4, strict=True)]
        self.v = (s[0], s[1], s[2])
        self.q = qnormalize((s[3], s[4], s[5], s[6]))
        self.w = (s[7], s[8], s[9])
        self._contact(thrust)
        self._specific_force(thrust, wind_ned_mps)

    def _contact(self, thrust: float) -> None:
        """Ground plane: no penetration; landing stops and levels the vehicle."""
        g = self.ground_d_m
        if self.p[2] < g:
            self.on_ground = False
            return
        self.p = (self.p[0], self.p[1], g)
        if self.v[2] >= 0.0 or thrust < self.cfg.mass_kg * GRAVITY_MPS2:
            self.v = (0.0, 0.0, 0.0)
            self.w = (0.0, 0.0, 0.0)
            self.q = level_with_yaw(yaw_of(self.q))
            self.on_ground = True

    def _specific_force(self, thrust: float, wind: V3) -> None:
        """(thrust + drag [+ ground reaction]) / m in body: the accelerometer's truth."""
        if self.on_ground:
            self._sf_body = rotate_inverse(self.q, (0.0, 0.0, -GRAVITY_MPS2))
            return
        c = self.cfg
        rx, ry, rz = rotate_inverse(self.q, (self.v[0] - wind[0], self.v[1] - wind[1], self.v[2] - wind[2]))
        kd = c.drag_linear_nspm + c.drag_quadratic_ns2pm2 * math.sqrt(rx * rx + ry * ry + rz * rz)
        m = c.mass_kg
        self._sf_body = (-kd * rx / m, -kd * ry / m, (-thrust - kd * rz) / m)

    def state(self, t_ns: int) -> BodyState:
        return BodyState(t_ns=t_ns, position_ned_m=self.p, velocity_ned_mps=self.v, q_wxyz=self.q,
                         rates_radps=self.w, specific_force_body_mps2=self._sf_body,
                         on_ground=self.on_ground, height_agl_m=self.ground_d_m - self.p[2])

    def energy_j(self) -> float:
        """Kinetic (translational + rotational) plus potential energy [J] (for tests)."""
        c = self.cfg
        v2 = sum(x * x for x in self.v)
        rot = 0.5 * (self._jx * self.w[0] ** 2 + self._jy * self.w[1] ** 2 + self._jz * self.w[2] ** 2)
        return 0.5 * c.mass_kg * v2 + rot + c.mass_kg * GRAVITY_MPS2 * (self.ground_d_m - self.p[2])
