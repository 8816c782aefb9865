"""The autopilot's parameter table (PARAM_REQUEST_LIST / PARAM_READ / PARAM_SET).

Names and defaults follow the personality's real parameters (PX4: MPC_THR_HOVER,
COM_OF_LOSS_T, COM_OBL_RC_ACT; ArduPilot: MOT_THST_HOVER, GUID_TIMEOUT, GUID_OPTIONS,
WPNAV_SPEED_UP/DN). Values are floats; ``kind`` is "int" or "float" (MAVLink
MAV_PARAM_TYPE_INT32 / REAL32 on the wire).
"""
from __future__ import annotations

import math

import msgspec


class ParamSpec(msgspec.Struct, frozen=True):
    """One parameter: name (<= 16 chars), default, kind, allowed [min, max], doc."""

    name: str
    default: float
    kind: str = "float"
    min: float = -math.inf
    max: float = math.inf
    doc: str = ""


def px4_params(hover_thrust: float) -> list[ParamSpec]:
    return [
        ParamSpec("MPC_THR_HOVER", hover_thrust, "float", 0.1, 0.8, "hover thrust, normalised 0..1"),
        ParamSpec("COM_OF_LOSS_T", 1.0, "float", 0.0, 60.0, "offboard loss timeout [s]"),
        ParamSpec("COM_OBL_RC_ACT", 0, "int", 0, 7,
                  "offboard loss action: 0 position, 1 altitude, 4 land, 5 hold (others -> land)"),
        ParamSpec("COM_DISARM_LAND", 2.0, "float", -1.0, 20.0, "disarm after landing [s], <0 never"),
        ParamSpec("MAV_SYS_ID", 1, "int", 1, 250, "system id"),
        ParamSpec("MIS_TAKEOFF_ALT", 2.5, "float", 0.0, 100.0, "AUTO.TAKEOFF height above the take-off point [m]"),
    ]


def ardupilot_params(hover_thrust: float) -> list[ParamSpec]:
    return [
        ParamSpec("MOT_THST_HOVER", hover_thrust, "float", 0.125, 0.6875, "hover throttle 0..1"),
        ParamSpec("GUID_TIMEOUT", 3.0, "float", 0.1, 5.0, "guided attitude-target timeout [s]"),
        ParamSpec("GUID_OPTIONS", 0, "int", 0, 65535,
                  "bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not climb rate"),
        ParamSpec("WPNAV_SPEED_UP", 250.0, "float", 10.0, 1000.0, "max climb rate [cm/s]"),
        ParamSpec("WPNAV_SPEED_DN", 150.0, "float", 10.0, 500.0, "max descent rate [cm/s]"),
        ParamSpec("LAND_SPEED", 50.0, "float", 30.0, 200.0, "final descent speed [cm/s]"),
        ParamSpec("DISARM_DELAY", 10, "int", 0, 127, "auto-disarm delay after landing [s]"),
        ParamSpec("SYSID_THISMAV", 1, "int", 1, 255, "system id"),
    ]


class ParamStore:
    """Ordered name -> value table with bounds; ``set`` rejects unknown/NaN/out-of-range."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self.specs = {s.name: s for s in specs}
        self.values = {s.name: float(s.default) for s in specs}

    def names(self) -> list[str]:
        return list(self.specs)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def get(self, name: str, default: float = 0.0) -> float:
        return self.values.get(name, default)

    def set(self, name: str, value: float) -> bool:
        """True if stored. Integers are rounded; out-of-range values are refused."""
        spec = self.specs.get(name)
        if spec is None or not math.isfinite(value) or not (spec.min <= value <= spec.max):
            return False
        self.values[name] = float(round(value)) if spec.kind == "int" else float(value)
        return True
