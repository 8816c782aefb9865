"""Control allocation of the hexrotor X: (collective thrust, body torque) -> six motor
commands, with saturation handled like PX4's multirotor mixer without airmode.

Effectiveness (per-rotor thrust T_i -> wrench): thrust = sum T_i, tau_x = -sum y_i T_i,
tau_y = sum x_i T_i, tau_z = sum s_i k_M T_i (physics.py). Its pseudo-inverse gives
T_i = T/6 + rp_i(tau_x, tau_y) + yaw_i(tau_z). When a rotor would leave [0, T_max] the
roll/pitch part is scaled down first around the collective, then the yaw part in the room
left (roll/pitch have priority over yaw). Commands invert the static rotor curve,
u_i = sqrt(T_i / T_max).
"""
from __future__ import annotations

import math

from services.sim.physics import ROTOR_SPIN, rotor_positions
from services.sim.vehicle import AirframeConfig


def _room(base: list[float], part: list[float], t_max: float) -> float:
    """Largest s in [0, 1] with 0 <= base_i + s part_i <= t_max for every rotor."""
    s = 1.0
    for b, p in zip(base, part, strict=False):
        if p > 1e-12:
            r = (t_max - b) / p
        elif p < -1e-12:
            r = (0.0 - b) / p
        else:
            continue
        if r < s:
            s = r
    return s if s > 0.0 else 0.0


class Mixer:
    """``mix(thrust_n, tau_nm) -> (commands[6], rp_saturated, yaw_saturated)``."""

    def __init__(self, cfg: AirframeConfig) -> None:
        self.t_max = cfg.rotor_thrust_max_n
        pos = rotor_positions(cfg.arm_length_m)
        sxx = sum(x * x for x, _ in pos)
        syy = sum(y * y for _, y in pos)
        self._roll = [-y / syy for _, y in pos]
        self._pitch = [x / sxx for x, _ in pos]
        self._yaw = [s / (6.0 * cfg.yaw_moment_per_thrust_m) for s in ROTOR_SPIN]

    def mix(self, thrust_n: float, tau_nm: tuple[float, float, float]) -> tuple[list[float], bool, bool]:
        t_max = self.t_max
        c = min(max(thrust_n / 6.0, 0.0), t_max)
        tx, ty, tz = tau_nm
        rp = [r * tx + p * ty for r, p in zip(self._roll, self._pitch, strict=False)]
        s_rp = _room([c] * 6, rp, t_max)
        base = [c + s_rp * r for r in rp]
        yaw = [k * tz for k in self._yaw]
        s_y = _room(base, yaw, t_max)
        cmds = [math.sqrt(min(max(b + s_y * y, 0.0), t_max) / t_max) for b, y in zip(base, yaw, strict=False)]
        return cmds, s_rp < 1.0 - 1e-9, s_y < 1.0 - 1e-9
