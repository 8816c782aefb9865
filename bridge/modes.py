"""Flight-mode numbers of the two autopilots, as they travel in HEARTBEAT.custom_mode and
MAV_CMD_DO_SET_MODE (names as ground stations show them).

PX4 (px4_custom_mode.h): custom_mode = main_mode << 16 | sub_mode << 24; DO_SET_MODE takes
param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.
ArduCopter: custom_mode is the mode number; DO_SET_MODE param2 = that number.
"""
from __future__ import annotations

#: PX4 (main, sub) of each mode the bridge names
PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.READY": (4, 1),
    "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3), "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6), "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
}
#: ArduCopter mode numbers
ARDUCOPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17,
    "SMART_RTL": 21, "GUIDED_NOGPS": 20,
}
#: the mode each personality flies external attitude setpoints in
OFFBOARD_MODE = {"px4": "OFFBOARD", "ardupilot": "GUIDED_NOGPS"}
#: modes in which the autopilot follows SET_ATTITUDE_TARGET
ATTITUDE_MODES = {"px4": {"OFFBOARD"}, "ardupilot": {"GUIDED", "GUIDED_NOGPS"}}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def mode_name(personality: str, custom_mode: int) -> str:
    """The mode's name, or "custom:<n>" when it is not in the tables."""
    if personality == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or (m != 4 and sub == 0)):
                return name
    elif personality == "ardupilot":
        for name, n in ARDUCOPTER_MODES.items():
            if n == custom_mode:
                return name
    return f"custom:{custom_mode}"


def set_mode_params(personality: str, name: str) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for a named mode; KeyError if unknown."""
    custom_enabled = 1.0  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if personality == "px4":
        main, sub = PX4_MODES[name]
        return custom_enabled, float(main), float(sub)
    if personality == "ardupilot":
        return custom_enabled, float(ARDUCOPTER_MODES[name]), 0.0
    raise KeyError(f"no mode table for autopilot {personality!r}")
