"""The autopilot's inner loops, like PX4's mc_att_control + mc_rate_control, at the
control rate (>= 250 Hz): quaternion attitude P -> body-rate setpoint -> rate PID with
anti-windup -> torque -> mixer -> six motor commands.

Attitude P (Brescianini, Hehn, D'Andrea 2013, as in PX4 AttitudeControl): the error
quaternion q_e = q^-1 (x) q_sp (shortest way, w >= 0) gives omega_sp = 2 K_att q_e,xyz,
clipped to the rate limits. Rate PID on angular acceleration: alpha = K_p e + I - K_d
d(omega)/dt (derivative on measurement), tau = J alpha. The integrator is clamped and
frozen while the mixer saturates that axis (anti-windup), and reset while landed.
Thrust: the normalised collective 0..1 maps linearly to 0..6 T_max, so the hover-thrust
parameter (m g / 6 T_max) is exactly hover.
"""
from __future__ import annotations

from schemas.frames import qconj, qmul
from services.sim.mixer import Mixer
from services.sim.vehicle import AirframeConfig, AttitudeGains


class AttitudeController:
    """``update(q, rates, q_sp, thrust_norm, dt_s, ...) -> motor commands[6]``."""

    def __init__(self, gains: AttitudeGains, airframe: AirframeConfig) -> None:
        self.g = gains
        self.airframe = airframe
        self.mixer = Mixer(airframe)
        #: per axis (K_p, K_i, K_d, J): the rate PID's gains and the inertia
        self._axes = tuple(zip(gains.rate_p_per_s, gains.rate_i_per_s2, gains.rate_d, airframe.inertia_kgm2,
                               strict=True))
        self._i = [0.0, 0.0, 0.0]
        self._prev_rates: tuple[float, float, float] | None = None
        self._sat_rp = False
        self._sat_yaw = False
        self.rate_sp = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        self._i = [0.0, 0.0, 0.0]
        self._prev_rates = None

    def attitude_p(self, q, q_sp) -> tuple[float, float, float]:
        """omega_sp = 2 K q_e,xyz with q_e = q^-1 q_sp (shortest), clipped [rad/s]."""
        e = qmul(qconj(q), q_sp)
        sgn = 2.0 if e[0] >= 0.0 else -2.0
        out = []
        for k in range(3):
            r = sgn * self.g.attitude_p_per_s[k] * e[k + 1]
            lim = self.g.rate_max_radps[k]
            out.append(max(-lim, min(lim, r)))
        return (out[0], out[1], out[2])

    def update(self, q, rates, q_sp, thrust_norm: float, dt_s: float,
               rate_sp=None, landed: bool = False, idle_cmd: float = 0.0) -> list[float]:
        """One control cycle. rate_sp overrides the attitude loop (body-rate mode).

        q, q_sp: (w, x, y, z); rates: body [rad/s]; thrust_norm: 0..1; landed: reset the
        integrators (PX4 does while landed); idle_cmd: command floor while armed.
        """
        sp = self.attitude_p(q, q_sp) if rate_sp is None else rate_sp
        self.rate_sp = sp
        if landed:
            self.reset()
        prev = self._prev_rates if self._prev_rates is not None else rates
        lim, integ, tau = self.g.rate_i_limit_radps2, self._i, [0.0, 0.0, 0.0]
        for k, (kp, ki, kd, jk) in enumerate(self._axes):
            e = sp[k] - rates[k]
            if not (self._sat_yaw if k == 2 else self._sat_rp):    # frozen while the mixer saturates
                integ[k] = max(-lim, min(lim, integ[k] + ki * e * dt_s))
            tau[k] = jk * (kp * e + integ[k] - kd * (rates[k] - prev[k]) / dt_s)
        self._prev_rates = rates
        thrust_n = min(max(thrust_norm, 0.0), 1.0) * 6.0 * self.airframe.rotor_thrust_max_n
        cmds, self._sat_rp, self._sat_yaw = self.mixer.mix(thrust_n, (tau[0], tau[1], tau[2]))
        if idle_cmd > 0.0:
            cmds = [c if c > idle_cmd else idle_cmd for c in cmds]
        return cmds
