"""A rogue publisher on the stack's bus (another process on loopback): setpoints carrying the
marker yaw (score.MARKER_YAW_RAD) at a rate, and forged estimates."""
from __future__ import annotations

import time

from schemas.messages import AttitudeSetpoint
from services.runtime.bus import Bus
from tests.faults.score import MARKER_YAW_RAD

ROGUE_ROLL_RAD = 0.45
ROGUE_THRUST_MPS2 = 2.0


def flood_setpoints(bus: Bus, rate_hz: float, duration_s: float, ahead_s: float, first_seq: int) -> int:
    """Publish marker setpoints (roll 0.45 rad, +2 m/s^2) at rate_hz for duration_s, each
    applying ahead_s after now on the stack's clock (monotonic), frame_seq from first_seq;
    returns how many were sent."""
    pub = bus.publisher(AttitudeSetpoint)
    n, period, t_end = 0, 1.0 / rate_hz, time.monotonic() + duration_s
    next_t = time.monotonic()
    while time.monotonic() < t_end:
        now = time.monotonic_ns()
        pub.put(AttitudeSetpoint(stamp_ns=now, roll_rad=ROGUE_ROLL_RAD, pitch_rad=0.0,
                                 thrust_accel_mps2=ROGUE_THRUST_MPS2, apply_at_ns=now + int(ahead_s * 1e9),
                                 yaw_rad=MARKER_YAW_RAD, frame_seq=first_seq + n))
        n += 1
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
    return n
