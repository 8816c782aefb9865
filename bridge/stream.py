"""What the bridge streams to the autopilot (core, time passed in): on every stream tick
(PX4 leaves OFFBOARD when the stream stops, COM_OF_LOSS_T) and on every LET application.
The rule, first match:

0. a pre-flight check fails (``blocked``: e.g. GUID_OPTIONS does not match the configured
   thrust semantics, bridge/param_sync.py): nothing at all;
1. failsafe latched, the autopilot in its attitude mode, for at most ``level_hover_max_s``
   since the failsafe began (the bounded failsafe behaviour, DESIGN.md §6 step 3): armed and
   flown (a setpoint of rule 2 went out since the arm), hover thrust at the brake's tilt
   (bridge/brake.py; level once it is done); else idle. After that, or in another mode,
   nothing;
2. armed, the setpoint producer alive, and the setpoint in force applied at or after the
   instant the autopilot was first reported armed (``armed_since_ns``): that setpoint;
3. offboard entry in progress, or in the attitude mode: idle (level, no lift). A disarmed
   or freshly armed vehicle gets nothing else until a live producer's setpoint has been
   applied after the arm (PX4 reports OFFBOARD again after a failsafe landing: a re-arm
   then does not fly the old setpoint or an open-loop hover away);
4. otherwise nothing.

``since_ns`` is when the current gap-free stream began (None while nothing is streamed):
the offboard entry's pre-stream condition. ``kind`` says what the last choice was.
"""
from __future__ import annotations

import msgspec

from bridge.let_scheduler import Applied
from bridge.setpoint_map import MavSetpoint, SetpointMapper

SETPOINT, HOVER, IDLE, NOTHING = "setpoint", "hover", "idle", ""


class StreamInputs(msgspec.Struct, frozen=True, kw_only=True):
    """The facts rules 0-4 decide on. current: the LET's setpoint in force (a
    bridge.let_scheduler.Applied: ``value``, ``applied_ns``); failsafe_since_ns: None when no
    failsafe is latched; brake_rp: the brake's (roll, pitch) [rad]; blocked: why a pre-flight
    check fails ("" = none)."""

    current: Applied | None
    failsafe_since_ns: int | None
    attitude_mode: bool
    entering: bool
    armed: bool
    producer_alive: bool
    brake_rp: tuple[float, float] = (0.0, 0.0)
    blocked: str = ""


class SetpointStream:
    """``choose`` applies the rule; ``sent``/``tick`` keep ``since_ns``; ``armed_since_ns``
    follows the reported armed state."""

    def __init__(self, level_hover_max_s: float) -> None:
        self.level_hover_max_ns = int(level_hover_max_s * 1e9)
        self.since_ns: int | None = None
        self.armed_since_ns: int | None = None
        self.flown = False          # a setpoint of rule 2 went out since the arm
        self.kind = NOTHING

    def choose(self, mapper: SetpointMapper, s: StreamInputs, now_ns: int) -> MavSetpoint | None:
        if not s.armed:
            self.armed_since_ns, self.flown = None, False
        elif self.armed_since_ns is None:
            self.armed_since_ns = now_ns
        sp, self.kind = self._rule(mapper, s, now_ns)
        self.flown = self.flown or self.kind == SETPOINT
        return sp

    def _rule(self, mapper: SetpointMapper, s: StreamInputs, now_ns: int) -> tuple[MavSetpoint | None, str]:
        cur = s.current.value if s.current is not None else None
        yaw = cur.yaw_rad if cur is not None else 0.0
        if s.blocked:
            return None, NOTHING
        if s.failsafe_since_ns is not None:
            if not s.attitude_mode or now_ns - s.failsafe_since_ns > self.level_hover_max_ns:
                return None, NOTHING
            return (mapper.hover(*s.brake_rp, yaw), HOVER) if s.armed and self.flown else (mapper.idle(yaw), IDLE)
        since = self.armed_since_ns
        if s.current is not None and s.producer_alive and since is not None and s.current.applied_ns >= since:
            return s.current.value, SETPOINT
        if s.entering or s.attitude_mode:
            return mapper.idle(yaw), IDLE
        return None, NOTHING

    def tick(self, mapper: SetpointMapper, s: StreamInputs, now_ns: int) -> MavSetpoint | None:
        """The setpoint to send now (None: a gap, which restarts ``since_ns``)."""
        sp = self.choose(mapper, s, now_ns)
        if sp is None:
            self.since_ns = None
        else:
            self.sent(now_ns)
        return sp

    def sent(self, now_ns: int) -> None:
        """A setpoint went out."""
        if self.since_ns is None:
            self.since_ns = now_ns
