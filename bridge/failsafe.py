"""The bridge's failsafe (DESIGN.md §6 step 3), a core with time passed in.

Triggers: no new accepted setpoint for ``stale_after_s`` once setpoints have started
("stale_setpoint"); the liveliness token of a critical service that was alive going away
("dead:<service>"); the autopilot's link lost (no HEARTBEAT for connection_timeout_s) while
it was last reported armed ("link_lost"). Then the same chain for all: the bridge streams
the level hover at once (``active``; bridge/stream.py, with the brake of bridge/brake.py),
and from ``safe_mode_after_s`` on asks the autopilot for its own safe mode until the
autopilot REPORTS it (an ACK is not enough: a mode set during ArduPilot's boot is ACKed and
then reset): ``update`` returns REQUEST_SAFE_MODE, the caller sends it and calls
``on_safe_mode_answer`` when the request is resolved (ACK or last timeout); the next request
goes ``safe_mode_retry_s`` after the following ``update`` while the reported mode is not the
safe mode. A link
cut therefore ends with the safe mode as soon as the link is back. Nothing is requested of
a disarmed autopilot (nothing to land). It stays latched: recovery only by an explicit
``reset`` (the ``reset_failsafe`` command), after which stale detection re-arms at the next
setpoint. It also tracks which services are alive (``alive``), for ``producer_alive``.
"""
from __future__ import annotations

from typing import Any

import msgspec

from bridge.config import FailsafeConfig
from schemas.mavlink_protocol import ARDUPILOT, PX4

NONE = "none"
LEVEL_HOVER = "level_hover"
REQUEST_SAFE_MODE = "request_safe_mode"


class FcuFacts(msgspec.Struct, frozen=True, kw_only=True):
    """What the autopilot reports now: link up (HEARTBEAT within the timeout), armed, mode."""

    connected: bool
    armed: bool
    mode: str
    personality: str

    @classmethod
    def of(cls, ap: Any, personality: str, now_ns: int, timeout_s: float) -> FcuFacts:
        """From a bridge.telemetry.AutopilotState."""
        return cls(connected=ap.connected(now_ns, timeout_s), armed=ap.armed, mode=ap.mode, personality=personality)


def safe_mode_name(personality: str, cfg: FailsafeConfig) -> str | None:
    """The configured safe mode of this autopilot (None when it is unknown)."""
    return {PX4: cfg.px4_safe_mode, ARDUPILOT: cfg.ardupilot_safe_mode}.get(personality)


class Failsafe:
    """``on_setpoint``/``on_liveliness`` feed it; ``update(now_ns, fcu)`` says what to do."""

    def __init__(self, cfg: FailsafeConfig) -> None:
        self.cfg = cfg
        self.critical = set(cfg.critical_services)
        self.reason = ""
        self.since_ns: int | None = None
        self.safe_mode_requested = False      # at least one request went out in this failsafe
        self.safe_mode_reported = False       # the autopilot reported the safe mode
        self.safe_mode_requests = 0
        self.triggers = 0
        self._outstanding = False
        self._answered = False
        self._next_request_ns = 0
        self._last_sp_ns: int | None = None
        self._seen: set[str] = set()
        self._dead: list[str] = []
        self._link_up = False
        self._armed = False
        self._link_lost = False
        self.alive: set[str] = set()

    @property
    def active(self) -> bool:
        return bool(self.reason)

    def on_setpoint(self, now_ns: int) -> None:
        """An accepted (finite) setpoint took effect."""
        self._last_sp_ns = now_ns

    def setpoint_age_s(self, now_ns: int) -> float:
        return 0.0 if self._last_sp_ns is None else (now_ns - self._last_sp_ns) / 1e9

    @property
    def producer_alive(self) -> bool:
        return self.cfg.producer_service in self.alive

    def on_liveliness(self, service: str, alive: bool) -> None:
        (self.alive.add if alive else self.alive.discard)(service)
        if service not in self.critical:
            return
        if alive:
            self._seen.add(service)
            if service in self._dead:
                self._dead.remove(service)
        elif service in self._seen and service not in self._dead:
            self._dead.append(service)

    def _observe(self, fcu: FcuFacts) -> None:
        if fcu.connected:
            self._link_up, self._armed, self._link_lost = True, fcu.armed, False
        elif self._link_up:
            self._link_up, self._link_lost = False, self._armed

    def update(self, now_ns: int, fcu: FcuFacts | None = None) -> str:
        """NONE, LEVEL_HOVER (stream the level hover) or REQUEST_SAFE_MODE (send it now)."""
        if fcu is not None:
            self._observe(fcu)
        if not self.active:
            reason = self._trigger(now_ns)
            if not reason:
                return NONE
            self.reason, self.since_ns = reason, now_ns
            self.safe_mode_requested = self.safe_mode_reported = self._outstanding = self._answered = False
            self._next_request_ns, self.triggers = 0, self.triggers + 1
        return REQUEST_SAFE_MODE if self._safe_mode_due(now_ns, fcu) else LEVEL_HOVER

    def _safe_mode_due(self, now_ns: int, fcu: FcuFacts | None) -> bool:
        if self._answered:                                     # the retry counts from the answer's tick
            self._answered, self._outstanding = False, False
            self._next_request_ns = now_ns + int(self.cfg.safe_mode_retry_s * 1e9)
        if fcu is not None and fcu.connected and fcu.armed and fcu.mode == safe_mode_name(fcu.personality, self.cfg):
            self.safe_mode_reported = True
        since = now_ns if self.since_ns is None else self.since_ns
        if (self.safe_mode_reported or self._outstanding or now_ns < self._next_request_ns
                or now_ns - since < self.cfg.safe_mode_after_s * 1e9):
            return False
        if fcu is not None and fcu.connected and not fcu.armed:
            return False                                       # disarmed: nothing to land
        self._outstanding = self.safe_mode_requested = True
        self.safe_mode_requests += 1
        return True

    def on_safe_mode_answer(self, ok: bool, text: str = "") -> None:
        """The last request was resolved (ACK, refusal or last timeout; the CommandTracker's
        ``done``); the next one may go ``safe_mode_retry_s`` after the next ``update``."""
        self._answered = self._outstanding

    def _trigger(self, now_ns: int) -> str:
        if self._dead:
            return f"dead:{self._dead[0]}"
        if self._link_lost:
            return "link_lost"
        if self._last_sp_ns is not None and now_ns - self._last_sp_ns > self.cfg.stale_after_s * 1e9:
            return "stale_setpoint"
        return ""

    def reset(self, force: bool = False) -> tuple[bool, str]:
        """Explicit recovery. Refused while a critical service is still dead or the link is
        still lost unless force (which forgets them until they come back)."""
        if not self.active:
            return True, "no failsafe active"
        still = [*self._dead, *(["the autopilot link"] if self._link_lost else [])]
        if still and not force:
            return False, f"refused: {', '.join(still)} still lost (use argument 'force')"
        was = self.reason
        for s in self._dead:
            self._seen.discard(s)
        self._dead.clear()
        self.reason, self.since_ns, self._link_lost = "", None, False
        self.safe_mode_requested = self.safe_mode_reported = self._outstanding = self._answered = False
        self._last_sp_ns = None
        return True, f"failsafe {was} cleared"
