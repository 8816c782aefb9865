"""The bridge's failsafe (DESIGN.md §6 step 3), a core with time passed in.

Triggers: no new accepted setpoint for ``stale_after_s`` once setpoints have started
("stale_setpoint"), or the liveliness token of a critical service that was alive going
away ("dead:<service>"). Then: the bridge streams level attitude with hover thrust at
once (``active``), and after ``safe_mode_after_s`` asks the autopilot for its own safe
mode (``update`` returns REQUEST_SAFE_MODE exactly once). It stays latched: recovery only
by an explicit ``reset`` (the ``reset_failsafe`` command), after which stale detection
re-arms at the next setpoint. It also tracks which services are alive (``alive``), for
``producer_alive``: the setpoint producer's token is present.
"""
from __future__ import annotations

from bridge.config import FailsafeConfig

NONE = "none"
LEVEL_HOVER = "level_hover"
REQUEST_SAFE_MODE = "request_safe_mode"


class Failsafe:
    """``on_setpoint``/``on_liveliness`` feed it; ``update(now_ns)`` says what to do."""

    def __init__(self, cfg: FailsafeConfig) -> None:
        self.cfg = cfg
        self.critical = set(cfg.critical_services)
        self.reason = ""
        self.since_ns: int | None = None
        self.safe_mode_requested = False
        self.triggers = 0
        self._last_sp_ns: int | None = None
        self._seen: set[str] = set()
        self._dead: list[str] = []
        self.alive: set[str] = set()

    @property
    def active(self) -> bool:
        return bool(self.reason)

    def on_setpoint(self, now_ns: int) -> None:
        """An accepted (finite) setpoint arrived."""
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

    def update(self, now_ns: int) -> str:
        """NONE, LEVEL_HOVER (stream level + hover) or REQUEST_SAFE_MODE (once)."""
        if not self.active:
            reason = self._trigger(now_ns)
            if not reason:
                return NONE
            self.reason, self.since_ns, self.safe_mode_requested = reason, now_ns, False
            self.triggers += 1
        since = now_ns if self.since_ns is None else self.since_ns
        if not self.safe_mode_requested and now_ns - since >= self.cfg.safe_mode_after_s * 1e9:
            self.safe_mode_requested = True
            return REQUEST_SAFE_MODE
        return LEVEL_HOVER

    def _trigger(self, now_ns: int) -> str:
        if self._dead:
            return f"dead:{self._dead[0]}"
        if self._last_sp_ns is not None and now_ns - self._last_sp_ns > self.cfg.stale_after_s * 1e9:
            return "stale_setpoint"
        return ""

    def reset(self, force: bool = False) -> tuple[bool, str]:
        """Explicit recovery. Refused while a critical service is still dead unless force
        (which forgets it until it comes back)."""
        if not self.active:
            return True, "no failsafe active"
        if self._dead and not force:
            return False, f"refused: {', '.join(self._dead)} still dead (use argument 'force')"
        was = self.reason
        for s in self._dead:
            self._seen.discard(s)
        self._dead.clear()
        self.reason, self.since_ns, self.safe_mode_requested = "", None, False
        self._last_sp_ns = None
        return True, f"failsafe {was} cleared"
