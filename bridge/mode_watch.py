"""Mode changes the bridge did not ask for (core): the autopilot leaving its attitude mode by
itself. ArduCopter resets a mode set early in its boot: GUIDED_NOGPS, set and ACKed, and then
STABILIZE once its RC mode switch is first read (RC_Channel::read_mode_switch); an RC mode
switch or the autopilot's own failsafe do the same in flight. The HEARTBEAT shows the new mode,
and nothing else does (ArduPilot sends no text for it).

``requested(mode)`` when the bridge asks for a mode (offboard entry, land, hold, the failsafe's
safe mode); ``on_mode(old, new)`` at each HEARTBEAT: a change out of the attitude mode to a
mode the bridge did not ask for is counted (``unrequested``) and returns the note ("" otherwise).
``note`` keeps it for fcu/status until the bridge next asks for a mode (ArduCopter's boot texts
would otherwise replace it within milliseconds).
"""
from __future__ import annotations

from collections.abc import Collection


class ModeWatch:
    """See the module doc. ``attitude_modes``: the modes that follow the stack's setpoints."""

    def __init__(self) -> None:
        self.wanted = ""
        self.unrequested = 0
        self.note = ""

    def requested(self, mode: str) -> None:
        self.wanted, self.note = mode, ""

    def on_mode(self, old: str, new: str, attitude_modes: Collection[str]) -> str:
        if not old or new == old or new == self.wanted or old not in attitude_modes:
            return ""
        self.unrequested += 1
        self.note = (f"mode {old} -> {new}, not asked for by the bridge (the autopilot's own: a boot-time mode reset, "
                     f"an RC mode switch or its failsafe); `offboard` again to fly")
        return self.note
