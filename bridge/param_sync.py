"""The autopilot parameters the bridge depends on, and the pre-flight check on them (core,
time passed in). Run at every connection (a new ParamSync per discovery).

MAVLink parameter protocol: PARAM_REQUEST_READ is answered by PARAM_VALUE; PARAM_SET is
answered by a PARAM_VALUE echoing the value now in force. Without an answer within
``timeout_s`` the request is sent again, at most ``retries`` times, then given up
(``failed``) -- except GUID_OPTIONS, which is asked for until it comes.

- Hover thrust (MPC_THR_HOVER / MOT_THST_HOVER), when ``hover_thrust_from_autopilot``:
  a value in (0.05, 0.95) replaces ``SetpointConfig.hover_thrust``.
- ArduPilot GUID_OPTIONS bit 3 (the thrust field read as thrust, else as a climb rate):
  read, and it must agree with ``ardupilot_thrust``. With ``ardupilot_set_guid_options``
  it is PARAM_SET to agree and the echo checked (ArduPilot saves every PARAM_SET to its
  permanent parameters: an explicit, documented choice, off by default).
- ArduPilot ATC_ANGLE_BOOST, with thrust semantics: when it answers, it must agree with
  ``ardupilot_angle_boost`` (else the tilt is compensated twice or never); no answer
  (an autopilot without it): the configured value is taken, with a warning.

``blocked`` is why the check fails ("" = it passes): until GUID_OPTIONS is read and agrees,
the bridge streams nothing and refuses arm / offboard with that text. The autopilot reads
the field by its own bit, so the bridge never follows the bit silently (a climb-rate "hold"
of 0.5 read as raw throttle climbed a real ArduCopter to 76 m).

``setpoint_config()`` is the SetpointConfig with the autopilot's hover thrust applied.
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
#: ArduCopter's angle boost switch (AC_AttitudeControl_Multi, 1 = on, its default)
ANGLE_BOOST_PARAM = "ATC_ANGLE_BOOST"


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
        self.guid_options: int | None = None       # ArduPilot: the value in force, once read
        self.angle_boost: bool | None = None       # ArduPilot: ATC_ANGLE_BOOST, once read
        self.waiting: dict[str, _Wait] = {}
        self.failed: list[str] = []

    def start(self, now_ns: int) -> list[ParamOut]:
        names = []
        if self.cfg.hover_thrust_from_autopilot and self.personality in HOVER_THRUST_PARAM:
            names.append(HOVER_THRUST_PARAM[self.personality])
        if self.personality == ARDUPILOT:
            names.append(GUID_OPTIONS_PARAM)
            if self.cfg.ardupilot_thrust == "thrust":
                names.append(ANGLE_BOOST_PARAM)
        return [self._ask(ParamRead(n), now_ns) for n in names]

    @property
    def blocked(self) -> str:
        """Why the pre-flight check fails ("" = it passes); see the module doc."""
        if self.personality != ARDUPILOT:
            return ""
        want = self.cfg.ardupilot_thrust
        if self.guid_options is None:
            return f"pre-flight: GUID_OPTIONS not read yet (it must say {want!r}): streaming nothing"
        has = "thrust" if self.guid_options & GUID_OPTIONS_THRUST_BIT else "climb_rate"
        if has != want:
            return (f"pre-flight: GUID_OPTIONS = {self.guid_options} says the thrust field is a {has}, "
                    f"but ardupilot_thrust = {want!r}: streaming nothing; "
                    f"{'set' if want == 'thrust' else 'clear'} GUID_OPTIONS bit 3 (8) on the autopilot, "
                    f"or set ardupilot_thrust = {has!r}")
        boost = self.cfg.ardupilot_angle_boost
        if want == "thrust" and self.angle_boost is not None and self.angle_boost != boost:
            return (f"pre-flight: ATC_ANGLE_BOOST = {int(self.angle_boost)} but ardupilot_angle_boost = "
                    f"{str(boost).lower()}: the tilt would be compensated {'never' if boost else 'twice'}; "
                    f"streaming nothing")
        return ""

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
        if name == ANGLE_BOOST_PARAM:
            self.angle_boost = int(value) != 0
            return []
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
        self.guid_options = value
        if self.blocked:
            log.warning("%s", self.blocked)
        return []

    def _give_up(self, name: str, value: int | None = None) -> list[ParamOut]:
        self.failed.append(name)
        log.warning("parameter %s: no %s after %d tries", name, "answer" if value is None else "match",
                    self.retries + 1)
        if name == GUID_OPTIONS_PARAM and value is not None:
            self.guid_options = value
        elif name == ANGLE_BOOST_PARAM:
            log.warning("no %s: ardupilot_angle_boost = %s taken as the autopilot's", name,
                        self.cfg.ardupilot_angle_boost)
        return []

    def due(self, now_ns: int) -> list[ParamOut]:
        """Re-sends of requests whose answer is overdue; the last timeout gives up."""
        out: list[ParamOut] = []
        for name, wait in list(self.waiting.items()):
            if now_ns < wait.deadline_ns:
                continue
            if wait.tries > self.retries and name != GUID_OPTIONS_PARAM:
                del self.waiting[name]
                self._give_up(name)
                continue
            if wait.tries > self.retries:                    # GUID_OPTIONS: asked for until it comes
                log.warning("no answer for %s after %d tries; asking again", name, wait.tries)
                wait.tries = 0
            wait.tries += 1
            wait.deadline_ns = now_ns + self.timeout_ns
            out.append(wait.out)
        return out

    def setpoint_config(self) -> SetpointConfig:
        """The configured SetpointConfig with the autopilot's hover thrust."""
        if self.hover_thrust is None:
            return self.cfg
        return msgspec.structs.replace(self.cfg, hover_thrust=self.hover_thrust)
