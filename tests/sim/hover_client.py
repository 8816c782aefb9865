"""A tiny outer loop used by the tests in the role of the companion computer: position
hold on a measured position/velocity (PD -> tilt and normalised thrust), the way the
bridge maps the MPC's u = [roll, pitch, thrust_accel] (DESIGN.md §2)."""
from __future__ import annotations

import math

G = 9.80665


def hold_command(pos_ned, vel_ned, target_ned, hover_thrust: float, kp: float = 2.0, kd: float = 2.5,
                 kp_xy: float = 0.8, kd_xy: float = 1.4) -> tuple[float, float, float]:
    """(roll, pitch, thrust_norm) that holds target_ned (yaw 0). PD on each axis."""
    a_n = kp_xy * (target_ned[0] - pos_ned[0]) - kd_xy * vel_ned[0]
    a_e = kp_xy * (target_ned[1] - pos_ned[1]) - kd_xy * vel_ned[1]
    a_up = kp * (pos_ned[2] - target_ned[2]) + kd * vel_ned[2]
    roll = max(-0.3, min(0.3, math.atan2(a_e, G)))
    pitch = max(-0.3, min(0.3, -math.atan2(a_n, G)))
    thrust = hover_thrust * (1.0 + a_up / G) / (math.cos(roll) * math.cos(pitch))
    return roll, pitch, max(0.0, min(1.0, thrust))
