"""MAVLink protocol facts shared by the bridge (companion side) and the sim (autopilot side).

Written once here, each with its source:
- flight modes of PX4 and ArduCopter as they travel in HEARTBEAT.custom_mode and
  MAV_CMD_DO_SET_MODE, derived from pymavlink's own maps (``mavutil.px4_map``,
  ``mavutil.mode_mapping_acm``); names as ground stations show them (PX4 AUTO sub modes
  as "AUTO.<SUB>", as QGroundControl does);
- the SET_ATTITUDE_TARGET type_mask bits (MAVLink common.xml ATTITUDE_TARGET_TYPEMASK);
- ArduCopter's GUID_OPTIONS bit 3 (SetAttitudeTarget_ThrustAsThrust);
- the hover-thrust and offboard-loss parameters of each autopilot;
- the MAVLink 2 signing key (32 bytes) from its text, and the signing check (signature first).

PX4 custom_mode (px4_custom_mode.h): main mode in bits 16-23, sub mode in bits 24-31;
DO_SET_MODE takes param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main, param3 = sub.
ArduCopter: custom_mode is the mode number; DO_SET_MODE param2 = that number.
Pure module: pymavlink tables and constants only, no I/O besides reading a key file.
"""
from __future__ import annotations

import hashlib
import os
import re
from typing import Any, Literal

os.environ.setdefault("MAVLINK20", "1")  # pymavlink speaks MAVLink 2 from the first byte
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

PX4: Literal["px4"] = "px4"
ARDUPILOT: Literal["ardupilot"] = "ardupilot"
#: the autopilot kinds the stack knows (VehicleStatus.autopilot)
Personality = Literal["px4", "ardupilot", "unknown"]

# ---- autopilot identity ---------------------------------------------------------------
#: MAV_AUTOPILOT of HEARTBEAT -> the personality name the stack uses
PERSONALITY_OF_AUTOPILOT: dict[int, Personality] = {mav.MAV_AUTOPILOT_PX4: PX4,
                                                    mav.MAV_AUTOPILOT_ARDUPILOTMEGA: ARDUPILOT}


def personality_of(autopilot: int) -> Personality:
    """MAV_AUTOPILOT -> "px4" / "ardupilot" / "unknown"."""
    return PERSONALITY_OF_AUTOPILOT.get(int(autopilot), "unknown")


# ---- PX4 modes --------------------------------------------------------------------------
PX4_MAIN_AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
PX4_MAIN_OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD


def _px4_modes() -> dict[str, tuple[int, int]]:
    """name -> (main, sub) from pymavlink's px4_map ((base_mode, main, sub) by name), AUTO
    sub modes renamed "AUTO.<name>"; plus AUTO.READY (main 4, sub 1 in px4_custom_mode.h,
    absent from px4_map)."""
    table = {(f"AUTO.{name}" if main == PX4_MAIN_AUTO else name): (int(main), int(sub))
             for name, (_base, main, sub) in mavutil.px4_map.items()}
    table["AUTO.READY"] = (PX4_MAIN_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY)
    return table


#: PX4 (main, sub) of each named mode
PX4_MODES: dict[str, tuple[int, int]] = _px4_modes()


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """custom_mode of a PX4 (main, sub) mode: main in bits 16-23, sub in bits 24-31."""
    return (int(main) & 0xFF) << 16 | (int(sub) & 0xFF) << 24


def px4_split(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


# ---- ArduCopter modes -------------------------------------------------------------------
#: ArduCopter mode number by name (pymavlink's mode_mapping_acm, inverted)
ARDUCOPTER_MODES: dict[str, int] = {name: int(n) for n, name in mavutil.mode_mapping_acm.items()}

# ---- modes of both ----------------------------------------------------------------------
#: the mode each personality flies external attitude setpoints in
OFFBOARD_MODE: dict[str, str] = {PX4: "OFFBOARD", ARDUPILOT: "GUIDED_NOGPS"}
#: modes in which the autopilot follows SET_ATTITUDE_TARGET
ATTITUDE_MODES: dict[str, frozenset[str]] = {PX4: frozenset({"OFFBOARD"}),
                                             ARDUPILOT: frozenset({"GUIDED", "GUIDED_NOGPS"})}


def custom_mode(personality: str, name: str) -> int:
    """HEARTBEAT.custom_mode of a named mode; KeyError if the mode or autopilot is unknown."""
    if personality == PX4:
        return px4_custom_mode(*PX4_MODES[name])
    if personality == ARDUPILOT:
        return ARDUCOPTER_MODES[name]
    raise KeyError(f"no mode table for autopilot {personality!r}")


def mode_name(personality: str, custom: int) -> str:
    """The mode's name, or "custom:<n>" when it is not in the tables. PX4: outside AUTO
    the main mode names the mode (sub modes such as POSCTL's are variants of it)."""
    if personality == PX4:
        main, sub = px4_split(custom)
        for name, (m, s) in PX4_MODES.items():
            if m == main and (s == sub or m != PX4_MAIN_AUTO):
                return name
    elif personality == ARDUPILOT:
        name = mavutil.mode_mapping_acm.get(int(custom))
        if name is not None:
            return name
    return f"custom:{custom}"


def set_mode_params(personality: str, name: str) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for a named mode; KeyError if unknown."""
    enabled = float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if personality == PX4:
        main, sub = PX4_MODES[name]
        return enabled, float(main), float(sub)
    if personality == ARDUPILOT:
        return enabled, float(ARDUCOPTER_MODES[name]), 0.0
    raise KeyError(f"no mode table for autopilot {personality!r}")


# ---- SET_ATTITUDE_TARGET ----------------------------------------------------------------
TYPEMASK_BODY_ROLL_RATE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE      # bit 0
TYPEMASK_BODY_PITCH_RATE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE    # bit 1
TYPEMASK_BODY_YAW_RATE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE        # bit 2
#: bit 5: use thrust_body (MAVLink common.xml since 2021; this pymavlink's enum lacks it)
TYPEMASK_THRUST_BODY_SET = 1 << 5
TYPEMASK_THROTTLE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE                  # bit 6
TYPEMASK_ATTITUDE_IGNORE = mav.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE                  # bit 7
#: body rates ignored: the autopilot follows the attitude quaternion and the thrust
TYPE_MASK_ATTITUDE_THRUST = (TYPEMASK_BODY_ROLL_RATE_IGNORE | TYPEMASK_BODY_PITCH_RATE_IGNORE
                             | TYPEMASK_BODY_YAW_RATE_IGNORE)

# ---- parameters -------------------------------------------------------------------------
#: ArduCopter GUID_OPTIONS bit 3 (SetAttitudeTarget_ThrustAsThrust): SET_ATTITUDE_TARGET's
#: thrust is a 0..1 thrust; clear: a climb rate (0.5 = hold)
GUID_OPTIONS_THRUST_BIT = 1 << 3
GUID_OPTIONS_PARAM = "GUID_OPTIONS"
#: the parameter holding the normalised hover thrust
HOVER_THRUST_PARAM: dict[str, str] = {PX4: "MPC_THR_HOVER", ARDUPILOT: "MOT_THST_HOVER"}
#: the parameter holding the external-setpoint loss timeout [s]
OFFBOARD_LOSS_TIMEOUT_PARAM: dict[str, str] = {PX4: "COM_OF_LOSS_T", ARDUPILOT: "GUID_TIMEOUT"}


def guid_options_with_thrust(value: int, thrust_as_thrust: bool) -> int:
    """GUID_OPTIONS with bit 3 set (thrust) or cleared (climb rate), other bits kept."""
    v = int(value)
    return v | GUID_OPTIONS_THRUST_BIT if thrust_as_thrust else v & ~GUID_OPTIONS_THRUST_BIT


# ---- signing ----------------------------------------------------------------------------
SIGNING_KEY_BYTES = 32
_HEX = re.compile(r"[0-9a-fA-F]+")


class SigningKeyError(ValueError):
    """A signing key that cannot be used (missing file, empty, malformed hex)."""


def signing_key(text: str | None = None, *, path: str | None = None) -> bytes:
    """The 32-byte MAVLink 2 signing key from its text, or from the file at ``path``.

    Text of hex digits only is the key itself and must be 64 digits; any other text is a
    passphrase, hashed with SHA-256 as MAVProxy's ``signing setup`` does. Surrounding
    whitespace is ignored. Raises SigningKeyError naming the source."""
    if (text is None) == (path is None):
        raise SigningKeyError("give the key text or a key file path, not both or neither")
    source = "signing key"
    if path is not None:
        source = f"signing key file {path!r}"
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except (OSError, UnicodeDecodeError) as e:
            raise SigningKeyError(f"{source}: {e}") from None
    assert text is not None
    key = text.strip()
    if not key:
        raise SigningKeyError(f"{source} is empty")
    if _HEX.fullmatch(key):
        if len(key) != 2 * SIGNING_KEY_BYTES:
            raise SigningKeyError(f"{source}: {len(key)} hex digits, a key is {2 * SIGNING_KEY_BYTES} "
                                  "(use a passphrase that is not all hex digits instead)")
        return bytes.fromhex(key)
    return hashlib.sha256(key.encode()).digest()


#: the signing timestamp's epoch, 2015-01-01 UTC [s since 1970]; its unit is 10 us
SIGNING_EPOCH_S = 1420070400
#: a stream not seen before is accepted if its timestamp is at most this far behind ours
#: (MAVLink signing spec: one minute) [10 us]
SIGNING_NEW_STREAM_WINDOW = 60 * 100_000


def signing_timestamp(unix_s: float) -> int:
    """The signing timestamp of a wall-clock instant [10 us since SIGNING_EPOCH_S]."""
    return int((max(unix_s, SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


class SignatureCheck:
    """The incoming-frame check of the MAVLink 2 signing spec, signature FIRST: a frame's
    timestamp counts only once its SHA-256 signature is right, so forged frames carrying the
    largest timestamp cannot poison a stream (pymavlink's own check records the timestamp
    before it checks the signature). Then, per stream (link id, system, component): the
    timestamp must increase; a new stream must be within SIGNING_NEW_STREAM_WINDOW of ours.
    Installed as ``mav.check_signature`` by ``enable_signing``."""

    def __init__(self, signing: object) -> None:
        self.signing: Any = signing
        self.replays = 0

    def __call__(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        s = self.signing
        if hashlib.sha256(bytes(s.secret_key) + bytes(msgbuf[:-6])).digest()[:6] != bytes(msgbuf[-6:]):
            return False
        stamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (msgbuf[-13], src_system, src_component)
        last = s.stream_timestamps.get(stream)
        if (last is not None and stamp <= last) or (last is None and stamp + SIGNING_NEW_STREAM_WINDOW < s.timestamp):
            self.replays += 1
            return False
        s.stream_timestamps[stream] = stamp
        s.timestamp = max(s.timestamp, stamp)
        return True


def enable_signing(mav: Any, key: bytes, link_id: int, unix_s: float) -> SignatureCheck:
    """Sign every outgoing frame of a pymavlink ``MAVLink`` object with ``key`` and check
    incoming ones with SignatureCheck; unsigned frames are rejected (no unsigned callback)."""
    s = mav.signing
    s.secret_key, s.sign_outgoing, s.link_id = key, True, link_id
    s.allow_unsigned_callback = None
    s.timestamp = max(int(s.timestamp), signing_timestamp(unix_s))
    check = SignatureCheck(s)
    mav.check_signature = check
    return check
