"""What the bridge learns in flight (core, time passed in): the hover thrust (hover_thrust.py)
and the attitude trim (tilt_trim.py), both from the same FlightAccel intervals."""
from __future__ import annotations

from bridge.config import SetpointConfig
from bridge.flight_accel import FlightAccel
from bridge.hover_thrust import HoverLearner
from bridge.setpoint_map import MavSetpoint
from bridge.tilt_trim import TrimLearner, nominal_accel_ned
from schemas.messages import StateEstimate


class InFlightLearning:
    """``commanded`` on every setpoint sent, ``on_estimate`` on every estimate; ``hover``, ``trim``."""

    def __init__(self, cfg: SetpointConfig) -> None:
        self.g = cfg.gravity_mps2
        self.accel = FlightAccel(cfg.hover_learn_min_height_m)
        self.hover, self.trim = HoverLearner(cfg), TrimLearner(cfg)

    def commanded(self, t_ns: int, sent: MavSetpoint | None) -> None:
        """What went out from t_ns on: the MPC's setpoint (as sent, trim included), or None (anything else)."""
        self.accel.commanded(t_ns, None if sent is None else nominal_accel_ned(
            sent.roll_rad, sent.pitch_rad, sent.yaw_rad, sent.thrust_accel_mps2, self.g))

    def on_estimate(self, est: StateEstimate) -> None:
        iv = self.accel.on_estimate(est)
        if iv is not None:
            self.hover.update(iv)
            self.trim.update(iv)
