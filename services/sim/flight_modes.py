"""Flight-mode numbering of the two personalities and the behaviour each mode runs.

PX4 custom_mode (px4_custom_mode.h): a 32-bit union, main mode in bits 16-23 and sub
mode in bits 24-31: custom_mode = main << 16 | sub << 24. Main modes: MANUAL 1,
ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6, STABILIZED 7; AUTO sub modes: TAKEOFF 2,
LOITER 3, MISSION 4, RTL 5, LAND 6.
ArduCopter custom_mode is the mode number: STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5,
LAND 9, GUIDED_NOGPS 20.

Behaviours (what the autopilot core runs): "attitude" (external setpoints), "position"
(hold position), "altitude" (level, hold altitude), "land", "stabilize" (level, no
throttle input: there is no RC in the sim).
"""
from __future__ import annotations

import msgspec

PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """custom_mode of a PX4 (main, sub) mode: main in bits 16-23, sub in bits 24-31."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_split(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class FlightMode(msgspec.Struct, frozen=True):
    """name: as shown by ground stations; custom_mode: on the wire; behaviour: see module."""

    name: str
    custom_mode: int
    behaviour: str


PX4_MODES: tuple[FlightMode, ...] = (
    FlightMode("ALTCTL", px4_custom_mode(2), "altitude"),
    FlightMode("POSCTL", px4_custom_mode(3), "position"),
    FlightMode("AUTO.LOITER", px4_custom_mode(4, 3), "position"),
    FlightMode("AUTO.LAND", px4_custom_mode(4, 6), "land"),
    FlightMode("OFFBOARD", px4_custom_mode(6), "attitude"),
)
#: modes that need RC sticks, refused because the sim has no RC (as PX4 refuses them)
PX4_RC_MODES = {px4_custom_mode(1): "MANUAL", px4_custom_mode(5): "ACRO", px4_custom_mode(7): "STABILIZED"}

ARDUPILOT_MODES: tuple[FlightMode, ...] = (
    FlightMode("STABILIZE", 0, "stabilize"),
    FlightMode("ALT_HOLD", 2, "altitude"),
    FlightMode("GUIDED", 4, "attitude"),
    FlightMode("LOITER", 5, "position"),
    FlightMode("LAND", 9, "land"),
    FlightMode("GUIDED_NOGPS", 20, "attitude"),
)


def mode_by_custom(modes: tuple[FlightMode, ...], custom_mode: int) -> FlightMode | None:
    for m in modes:
        if m.custom_mode == custom_mode:
            return m
    return None


def mode_by_name(modes: tuple[FlightMode, ...], name: str) -> FlightMode | None:
    for m in modes:
        if m.name == name.upper():
            return m
    return None
