"""The modes the sim autopilot flies and the behaviour each runs. The numbers on the wire
(HEARTBEAT.custom_mode) come from the one MAVLink facts module, schemas/mavlink_protocol.py.

Behaviours (what the autopilot core runs): "attitude" (external setpoints), "position"
(hold position), "altitude" (level, hold altitude), "land", "stabilize" (level, no
throttle input: there is no RC in the sim), "takeoff" (climb to the take-off height over the
take-off point, then the personality's loiter mode).
"""
from __future__ import annotations

import msgspec

from schemas.mavlink_protocol import ARDUPILOT, PX4, custom_mode


class FlightMode(msgspec.Struct, frozen=True):
    """name: as shown by ground stations; custom_mode: on the wire; behaviour: see module."""

    name: str
    custom_mode: int
    behaviour: str


def _table(personality: str, behaviours: dict[str, str]) -> tuple[FlightMode, ...]:
    return tuple(FlightMode(name, custom_mode(personality, name), b) for name, b in behaviours.items())


PX4_MODES = _table(PX4, {"ALTCTL": "altitude", "POSCTL": "position", "AUTO.LOITER": "position",
                         "AUTO.LAND": "land", "AUTO.TAKEOFF": "takeoff", "OFFBOARD": "attitude"})
#: modes that need RC sticks, refused because the sim has no RC (as PX4 refuses them)
PX4_RC_MODES = {custom_mode(PX4, name): name for name in ("MANUAL", "ACRO", "STABILIZED")}

ARDUPILOT_MODES = _table(ARDUPILOT, {"STABILIZE": "stabilize", "ALT_HOLD": "altitude", "GUIDED": "attitude",
                                     "LOITER": "position", "LAND": "land", "GUIDED_NOGPS": "attitude"})


def mode_by_custom(modes: tuple[FlightMode, ...], custom: int) -> FlightMode | None:
    for m in modes:
        if m.custom_mode == custom:
            return m
    return None


def mode_by_name(modes: tuple[FlightMode, ...], name: str) -> FlightMode | None:
    for m in modes:
        if m.name == name.upper():
            return m
    return None
