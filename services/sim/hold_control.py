"""The autopilot's own outer loop for its hold / land / climb-rate modes (PX4 POSCTL,
ALTCTL, AUTO.LAND; ArduPilot LOITER, ALT_HOLD, LAND and GUIDED_NOGPS climb-rate thrust).

Cascade like PX4's PositionControl: position P -> velocity setpoint (clipped) ->
velocity P (+ I on the vertical axis) -> acceleration setpoint a_sp (NED). The thrust
vector is then f = g e_z - a_sp (specific force needed), tilt from its horizontal part
rotated into the heading frame (roll = atan(a_right / g), pitch = -atan(a_fwd / g), small-
angle mapping clipped to tilt_max), and the collective thrust_norm = hover * f_z / (g cos
tilt) (hover thrust parameter = exactly hover at 1 g). Uses the autopilot's view of the
state (the truth here: the sim's autopilot has a perfect EKF).
"""
from __future__ import annotations

import math

from schemas.frames import from_euler
from services.sim.physics import BodyState
from services.sim.vehicle import GRAVITY_MPS2, HoldGains

MAX_HORIZONTAL_SPEED_MPS = 2.0
MAX_VERTICAL_SPEED_MPS = 3.0


class HoldController:
    """``update(state, dt_s, hover, target_ne=None, target_d=None, vd_sp=None)``.

    target_ne: (n, e) to hold [m] or None (level, no horizontal control);
    target_d: NED down position to hold [m] or None; vd_sp: a vertical-speed setpoint
    [m/s, NED, + down] used when target_d is None. Returns (roll, pitch, thrust_norm).
    """

    def __init__(self, gains: HoldGains) -> None:
        self.g = gains
        self._iz = 0.0
        self._climb_target_d: float | None = None

    def reset(self) -> None:
        self._iz = 0.0
        self._climb_target_d = None

    def _vertical(self, st: BodyState, dt_s: float, target_d, vd_sp) -> float:
        """Down acceleration setpoint [m/s^2] from the position or speed setpoint."""
        g = self.g
        z = st.position_ned_m[2]
        if target_d is not None:
            self._climb_target_d = None
            vd_sp = g.pos_p_vertical_per_s * (target_d - z)
        else:
            # a climb rate moves a position target (ArduPilot set_pos_target_z_from_climb_rate),
            # so climb rate 0 holds altitude instead of drifting; the leash stops wind-up
            vd_sp = vd_sp or 0.0
            t = z if self._climb_target_d is None else self._climb_target_d + vd_sp * dt_s
            self._climb_target_d = max(z - 0.5, min(z + 0.5, t))
            vd_sp = vd_sp + g.pos_p_vertical_per_s * (self._climb_target_d - z)
        vd_sp = max(-MAX_VERTICAL_SPEED_MPS, min(MAX_VERTICAL_SPEED_MPS, vd_sp))
        e = vd_sp - st.velocity_ned_mps[2]
        if not st.on_ground:
            self._iz = max(-3.0, min(3.0, self._iz + g.vel_i_vertical_per_s2 * e * dt_s))
        return g.vel_p_vertical_per_s * e + self._iz

    def _horizontal(self, st: BodyState, target_ne) -> tuple[float, float]:
        if target_ne is None:
            return 0.0, 0.0
        g = self.g
        p, v = st.position_ned_m, st.velocity_ned_mps
        vn = g.pos_p_horizontal_per_s * (target_ne[0] - p[0])
        ve = g.pos_p_horizontal_per_s * (target_ne[1] - p[1])
        sp = math.hypot(vn, ve)
        if sp > MAX_HORIZONTAL_SPEED_MPS:
            vn, ve = vn * MAX_HORIZONTAL_SPEED_MPS / sp, ve * MAX_HORIZONTAL_SPEED_MPS / sp
        return g.vel_p_horizontal_per_s * (vn - v[0]), g.vel_p_horizontal_per_s * (ve - v[1])

    def update(self, st: BodyState, dt_s: float, hover: float, yaw_rad: float,
               target_ne=None, target_d=None, vd_sp=None):
        """(q_sp (w,x,y,z), thrust_norm) for this control cycle."""
        ad = self._vertical(st, dt_s, target_d, vd_sp)
        an, ae = self._horizontal(st, target_ne)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        a_fwd, a_right = c * an + s * ae, -s * an + c * ae
        lim = self.g.tilt_max_rad
        roll = max(-lim, min(lim, math.atan2(a_right, GRAVITY_MPS2)))
        pitch = max(-lim, min(lim, -math.atan2(a_fwd, GRAVITY_MPS2)))
        fz = max(0.1 * GRAVITY_MPS2, GRAVITY_MPS2 - ad)
        thrust = hover * fz / GRAVITY_MPS2 / (math.cos(roll) * math.cos(pitch))
        return from_euler(roll, pitch, yaw_rad), max(0.0, min(1.0, thrust))
