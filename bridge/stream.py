"""What the bridge streams to the autopilot between MPC outputs (core, time passed in).

PX4 leaves OFFBOARD when the setpoint stream stops (COM_OF_LOSS_T), so the bridge re-sends
at stream_rate_hz. The rule, first match:

1. failsafe latched: level attitude (yaw kept) with hover thrust, while the autopilot is
   in its attitude mode and for at most ``level_hover_max_s`` since the failsafe began
   (the bounded failsafe behaviour, DESIGN.md §6 step 3); after that nothing, and the
   autopilot's own offboard-loss failsafe acts if the safe-mode request did not;
2. a setpoint in force (the LET's current one): that setpoint;
3. offboard entry in progress, or in the attitude mode without a setpoint yet: level
   attitude with hover thrust only if the vehicle is armed and the setpoint producer is
   alive, else idle (no lift): no thrust goes to an armed vehicle nobody controls;
4. otherwise nothing.

``since_ns`` is when the current gap-free stream began (None while nothing is streamed):
the offboard entry's pre-stream condition.
"""
from __future__ import annotations

import msgspec

from bridge.setpoint_map import MavSetpoint, SetpointMapper


class StreamInputs(msgspec.Struct, frozen=True, kw_only=True):
    """The facts rule 1-4 decide on. failsafe_since_ns: None when no failsafe is latched."""

    current: MavSetpoint | None
    failsafe_since_ns: int | None
    attitude_mode: bool
    entering: bool
    armed: bool
    producer_alive: bool


class SetpointStream:
    """``choose`` applies the rule; ``sent``/``tick`` keep ``since_ns``."""

    def __init__(self, level_hover_max_s: float) -> None:
        self.level_hover_max_ns = int(level_hover_max_s * 1e9)
        self.since_ns: int | None = None

    def choose(self, mapper: SetpointMapper, s: StreamInputs, now_ns: int) -> MavSetpoint | None:
        yaw = s.current.yaw_rad if s.current is not None else 0.0
        if s.failsafe_since_ns is not None:
            bounded = now_ns - s.failsafe_since_ns <= self.level_hover_max_ns
            return mapper.level_hover(yaw) if s.attitude_mode and bounded else None
        if s.current is not None:
            return s.current
        if s.entering or s.attitude_mode:
            return mapper.level_hover(yaw) if s.armed and s.producer_alive else mapper.idle(yaw)
        return None

    def tick(self, mapper: SetpointMapper, s: StreamInputs, now_ns: int) -> MavSetpoint | None:
        """The stream tick's setpoint (None: a gap, which restarts ``since_ns``)."""
        sp = self.choose(mapper, s, now_ns)
        if sp is None:
            self.since_ns = None
        else:
            self.sent(now_ns)
        return sp

    def sent(self, now_ns: int) -> None:
        """A setpoint went out (a stream tick or a LET application)."""
        if self.since_ns is None:
            self.since_ns = now_ns
