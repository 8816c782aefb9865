"""The hover thrust learned in flight (core, time passed in; issue 11 "thrust done right").

The parameter (MPC_THR_HOVER / MOT_THST_HOVER) is often off (a hexa read 0.390 and hovered at
0.369): the MPC's thrust_accel then does not give the acceleration it asks for, and the
failsafe's level hover climbs. The mapper sends T = T_hover (g + a) / (g cos r cos p) with
T_hover = parameter * scale; the vehicle answers with the vertical acceleration
a_meas = (scale / scale_true) (g + a) - g, so the error e = a_meas - a is zero exactly at
the true scale. A bounded integral drives it there:

    d(scale)/dt = -k * scale * e / (g + a)        (k = hover_learn_gain_per_s [1/s])

scale held to [1 - f, 1 + f] (f = hover_learn_max_fraction). a_meas and a (the mean
thrust_accel sent) come from flight_accel.FlightAccel; |e| is clipped to ERROR_CLIP_MPS2.
"""
from __future__ import annotations

from bridge.config import SetpointConfig
from bridge.flight_accel import AccelInterval

#: bound of one interval's acceleration error (an outlier of the estimate counts no more) [m/s^2]
ERROR_CLIP_MPS2 = 3.0


class HoverLearner:
    """``update`` on every FlightAccel interval; ``scale``."""

    def __init__(self, cfg: SetpointConfig) -> None:
        self.k, self.f, self.g = cfg.hover_learn_gain_per_s, cfg.hover_learn_max_fraction, cfg.gravity_mps2
        self.scale = 1.0
        self.updates = 0

    def update(self, iv: AccelInterval) -> None:
        """One interval: the up acceleration measured against the thrust_accel sent."""
        if self.k == 0.0:
            return
        a_cmd, a_meas = -float(iv.sent[2]), -float(iv.accel_ned_mps2[2])
        e = max(-ERROR_CLIP_MPS2, min(ERROR_CLIP_MPS2, a_meas - a_cmd))
        scale = self.scale - self.k * self.scale * e / max(self.g + a_cmd, 0.5 * self.g) * iv.dt_s
        self.scale = max(1.0 - self.f, min(1.0 + self.f, scale))
        self.updates += 1
