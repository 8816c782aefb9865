"""The autopilot parameters the bridge depends on (core, time passed in).

MAVLink parameter protocol: PARAM_REQUEST_READ is answered by PARAM_VALUE; PARAM_SET is
answered by a PARAM_VALUE echoing the value now in force. Without an answer within
``timeout_s`` the request is sent again, at most ``retries`` times, then given up
(``failed``, the configured value stays).

- Hover thrust (MPC_THR_HOVER / MOT_THST_HOVER), when ``hover_thrust_from_autopilot``:
  a value in (0.05, 0.95) replaces ``SetpointConfig.hover_thrust``.
- ArduPilot GUID_OPTIONS bit 3 (thrust field read as thrust, else as a climb rate):
  with ``ardupilot_set_guid_options`` it is PARAM_SET to match ``ardupilot_thrust`` and
  the echo is checked; without, it is read and the bridge's thrust semantics follow the
  autopilot's bit, because the autopilot reads the field by its own bit.

``setpoint_config()`` is the SetpointConfig with what the autopilot said applied.
"""
from __future__ import annotations

import logging

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mav

from bridge.config import SetpointConfig
from schemas.mavlink_protocol import (
    ARDUPILOT,
    GUID_OPTIONS_PARAM,
    GUID_OPTIONS_THRUST_BIT,
    HOVER_THRUST_PARAM,
    guid_options_with_thrust,
)

log = logging.getLogger(__name__)

#: accepted range of a hover thrust read from the autopilot (exclusive) [0..1]
HOVER_THRUST_RANGE = (0.05, 0.95)


class ParamRead(msgspec.Struct, frozen=True):
    """Send PARAM_REQUEST_READ for ``name``."""

    name: str


class ParamWrite(msgspec.Struct, frozen=True):
    """Send PARAM_SET ``name`` = ``value`` (of MAV_PARAM_TYPE ``mav_param_type``)."""

    name: str
    value: float
    mav_param_type: int


ParamOut = ParamRead | ParamWrite


class _Wait(msgspec.Struct):
    """One request awaiting its PARAM_VALUE. deadline_ns: when the current try times out."""

    out: ParamOut
    deadline_ns: int
    tries: int = 1


class ParamSync:
    """``start`` at discovery; feed ``on_value`` with every PARAM_VALUE; ``due`` on a timer.
    Each returns the requests to send now."""

    def __init__(self, cfg: SetpointConfig, personality: str, timeout_s: float, retries: int) -> None:
        self.cfg = cfg
        self.personality = personality
        self.timeout_ns = int(timeout_s * 1e9)
        self.retries = retries
        self.hover_thrust: float | None = None
        self.thrust_semantics: str | None = None   # ArduPilot: what GUID_OPTIONS bit 3 says
        self.waiting: dict[str, _Wait] = {}
        self.failed: list[str] = []

    def start(self, now_ns: int) -> list[ParamOut]:
        names = []
        if self.cfg.hover_thrust_from_autopilot and self.personality in HOVER_THRUST_PARAM:
            names.append(HOVER_THRUST_PARAM[self.personality])
        if self.personality == ARDUPILOT:
            names.append(GUID_OPTIONS_PARAM)
        return [self._ask(ParamRead(n), now_ns) for n in names]

    def _ask(self, out: ParamOut, now_ns: int) -> ParamOut:
        self.waiting[out.name] = _Wait(out=out, deadline_ns=now_ns + self.timeout_ns)
        return out

    def on_value(self, name: str, value: float, now_ns: int) -> list[ParamOut]:
        """A PARAM_VALUE arrived; unrequested names are ignored."""
        wait = self.waiting.pop(name, None)
        if wait is None:
            return []
        if name == GUID_OPTIONS_PARAM:
            return self._on_guid_options(int(value), wait, now_ns)
        lo, hi = HOVER_THRUST_RANGE
        if lo < value < hi:
            self.hover_thrust = float(value)
            log.info("hover thrust %.3f from %s", value, name)
        else:
            log.warning("%s = %.3f outside (%.2f, %.2f): hover thrust %.3f kept", name, value, lo, hi,
                        self.cfg.hover_thrust)
        return []

    def _on_guid_options(self, value: int, wait: _Wait, now_ns: int) -> list[ParamOut]:
        want_thrust = self.cfg.ardupilot_thrust == "thrust"
        want = guid_options_with_thrust(value, want_thrust)
        if self.cfg.ardupilot_set_guid_options and want != value:
            if isinstance(wait.out, ParamWrite):      # the echo says the set did not take
                log.warning("GUID_OPTIONS is %d after setting %d", value, want)
            if wait.tries > self.retries:
                return self._give_up(GUID_OPTIONS_PARAM, value)
            out = self._ask(ParamWrite(GUID_OPTIONS_PARAM, float(want), mav.MAV_PARAM_TYPE_INT32), now_ns)
            self.waiting[GUID_OPTIONS_PARAM].tries = wait.tries + 1
            return [out]
        self.thrust_semantics = "thrust" if value & GUID_OPTIONS_THRUST_BIT else "climb_rate"
        if self.thrust_semantics != self.cfg.ardupilot_thrust:
            log.warning("GUID_OPTIONS bit 3 %s: the thrust field is a %s, not a %s as configured; "
                        "following the autopilot", "set" if value & GUID_OPTIONS_THRUST_BIT else "clear",
                        self.thrust_semantics, self.cfg.ardupilot_thrust)
        return []

    def _give_up(self, name: str, value: int | None = None) -> list[ParamOut]:
        self.failed.append(name)
        log.warning("parameter %s: no %s after %d tries", name, "answer" if value is None else "match",
                    self.retries + 1)
        if name == GUID_OPTIONS_PARAM and value is not None:
            self.thrust_semantics = "thrust" if value & GUID_OPTIONS_THRUST_BIT else "climb_rate"
        return []

    def due(self, now_ns: int) -> list[ParamOut]:
        """Re-sends of requests whose answer is overdue; the last timeout gives up."""
        out: list[ParamOut] = []
        for name, wait in list(self.waiting.items()):
            if now_ns < wait.deadline_ns:
                continue
            if wait.tries > self.retries:
                del self.waiting[name]
                self._give_up(name)
                continue
            wait.tries += 1
            wait.deadline_ns = now_ns + self.timeout_ns
            out.append(wait.out)
        return out

    def setpoint_config(self) -> SetpointConfig:
        """The configured SetpointConfig with the autopilot's hover thrust and thrust semantics."""
        cfg = self.cfg
        if self.hover_thrust is not None:
            cfg = msgspec.structs.replace(cfg, hover_thrust=self.hover_thrust)
        if self.thrust_semantics is not None:
            cfg = msgspec.structs.replace(cfg, ardupilot_thrust=self.thrust_semantics)
        return cfg
