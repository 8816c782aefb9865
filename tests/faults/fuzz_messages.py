"""Valid-CRC MAVLink 2 messages of every id of pymavlink's ardupilotmega dialect (common.xml
included) with random field values: integers over their type's whole range, floats among
normal values, 0, +-inf, NaN and huge ones, strings of random bytes; target_system is mostly
the autopilot's (1), so the handlers see them."""
from __future__ import annotations

import math
import os
import random

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

_INT_BITS = {"int8_t": (8, True), "uint8_t": (8, False), "int16_t": (16, True), "uint16_t": (16, False),
             "int32_t": (32, True), "uint32_t": (32, False), "int64_t": (64, True), "uint64_t": (64, False),
             "uint8_t_mavlink_version": (8, False)}
_FLOATS = (0.0, 1.0, -1.0, math.nan, math.inf, -math.inf, 1e30, -1e30, 0.5)


def _scalar(rng: random.Random, kind: str, name: str):
    if kind in ("float", "double"):
        return rng.choice(_FLOATS) if rng.random() < 0.5 else rng.gauss(0.0, 100.0)
    if kind == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 8)))
    bits, signed = _INT_BITS[kind]
    if name == "target_system" and rng.random() < 0.8:
        return 1
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return rng.choice((lo, hi, 0, 1, rng.randint(lo, hi)))


def random_message(rng: random.Random, cls) -> mav.MAVLink_message:
    args: list = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        n = cls.array_lengths[cls.ordered_fieldnames.index(name)]
        if kind == "char":
            args.append(bytes(rng.randrange(256) for _ in range(rng.randrange(0, max(n, 1) + 1))))
        elif n:
            args.append([_scalar(rng, kind, name) for _ in range(n)])
        else:
            args.append(_scalar(rng, kind, name))
    return cls(*args)


#: the commands the sim's endpoint runs (services/sim/mavlink_endpoint.py), fuzzed on purpose
#: since a random uint16 seldom hits one
COMMANDS = (mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_NAV_LAND,
            mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_GET_MESSAGE_INTERVAL,
            mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)


def every_id(seed: int, rounds: int) -> tuple[list[bytes], set[int]]:
    """Packed frames: ``rounds`` random messages of every id, plus ``rounds`` COMMAND_LONG and
    COMMAND_INT of each command the sim runs, in a shuffled order; and the ids packed."""
    rng = random.Random(seed)
    packer = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    msgs = [random_message(rng, cls) for cls in list(mav.mavlink_map.values()) * rounds]
    for cls in (mav.MAVLink_command_long_message, mav.MAVLink_command_int_message):
        for cmd in COMMANDS * rounds:
            m = random_message(rng, cls)
            m.command, m.target_system = cmd, 1
            msgs.append(m)
    rng.shuffle(msgs)
    return [m.pack(packer, force_mavlink1=False) for m in msgs], {type(m).id for m in msgs}
