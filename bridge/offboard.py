"""Offboard entry (core, time passed in): stream first, ask for the mode, then wait until
the autopilot reports it.

PX4 enters OFFBOARD only when setpoints are already streaming (PX4 user guide, "Offboard
Mode": the vehicle must receive a setpoint stream, > 2 Hz, before the switch), so for PX4
the bridge streams for ``prestream_s`` first; ArduPilot's GUIDED_NOGPS has no such rule.
An ACK only says the command was accepted; the entry succeeds when a HEARTBEAT reports the
mode, and fails when the ACK refuses it or the mode is not reported within
``confirm_timeout_s`` of the ACK.

States: PRESTREAM -> COMMANDED (MAV_CMD_DO_SET_MODE sent; the CommandTracker does ACK and
retries) -> CONFIRMING -> done (an OffboardResult answering the request).
"""
from __future__ import annotations

from typing import Any

import msgspec

from bridge.commands import MavCommand, set_mode_command
from schemas.mavlink_protocol import OFFBOARD_MODE, PX4

IDLE = "idle"
PRESTREAM = "prestream"
COMMANDED = "commanded"
CONFIRMING = "confirming"


class OffboardResult(msgspec.Struct, frozen=True):
    """The answer to the ``offboard`` request (the Command that asked)."""

    request: Any
    ok: bool
    text: str


class OffboardEntry:
    """``start``, then ``step`` on every stream tick and ``on_ack`` with the set-mode ACK.
    Each returns the command to send, the result, or None (nothing to do now)."""

    def __init__(self, prestream_s: float, confirm_timeout_s: float) -> None:
        self.prestream_ns = int(prestream_s * 1e9)
        self.confirm_timeout_ns = int(confirm_timeout_s * 1e9)
        self.state = IDLE
        self.request: Any = None
        self.personality = ""
        self.mode = ""
        self.deadline_ns = 0

    @property
    def entering(self) -> bool:
        return self.state != IDLE

    def start(self, request: Any, personality: str) -> OffboardResult | None:
        """Begin an entry; a refusal (already entering, no offboard mode) is returned at once."""
        if self.entering:
            return OffboardResult(request, False, "offboard entry already in progress")
        mode = OFFBOARD_MODE.get(personality)
        if mode is None:
            return OffboardResult(request, False, f"no offboard mode for autopilot {personality!r}")
        self.state, self.request, self.personality, self.mode = PRESTREAM, request, personality, mode
        return None

    def step(self, now_ns: int, streaming_since_ns: int | None, reported_mode: str
             ) -> MavCommand | OffboardResult | None:
        if self.state == PRESTREAM:
            need_ns = self.prestream_ns if self.personality == PX4 else 0
            if streaming_since_ns is None or now_ns - streaming_since_ns < need_ns:
                return None
            self.state = COMMANDED
            return set_mode_command(self.personality, self.mode)
        if self.state == CONFIRMING:
            if reported_mode == self.mode:
                return self._finish(True, f"mode {self.mode}: accepted and reported")
            if now_ns >= self.deadline_ns:
                return self._finish(False, f"mode {self.mode}: accepted, but the autopilot still reports "
                                           f"{reported_mode or 'no mode'}")
        return None

    def on_ack(self, ok: bool, text: str, now_ns: int) -> OffboardResult | None:
        """The set-mode command's outcome (CommandTracker ``done``)."""
        if self.state != COMMANDED:
            return None
        if not ok:
            return self._finish(False, text)
        self.state, self.deadline_ns = CONFIRMING, now_ns + self.confirm_timeout_ns
        return None

    def cancel(self, why: str) -> OffboardResult | None:
        """Abandon an entry in progress (e.g. the failsafe latched)."""
        return self._finish(False, f"offboard entry cancelled: {why}") if self.entering else None

    def _finish(self, ok: bool, text: str) -> OffboardResult:
        result = OffboardResult(self.request, ok, text)
        self.state, self.request = IDLE, None
        return result
