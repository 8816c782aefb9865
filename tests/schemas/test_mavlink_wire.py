"""schemas/mavlink_wire.py gives pymavlink's bytes and message objects exactly: every
numeric message of the ardupilotmega dialect, random field values (seeded), full and
zero-truncated payloads; bad CRCs and signed parsers take pymavlink's own path."""
from __future__ import annotations

import random
import re
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from schemas import mavlink_wire

_BITS = {"b": 8, "B": 8, "h": 16, "H": 16, "i": 32, "I": 32, "q": 64, "Q": 64}


def _value(rng: random.Random, ch: str) -> float | int:
    if ch in "fd":
        return rng.choice([0.0, -0.0, rng.uniform(-1e3, 1e3)])
    bits = _BITS[ch]
    v = rng.choice([0, rng.getrandbits(bits)])
    return v - (1 << bits) if ch.islower() and v >= 1 << (bits - 1) else v


def _frame(rng: random.Random, cls: type, truncate: bool) -> bytearray:
    """A valid MAVLink 2 frame of ``cls`` with random field values."""
    fmt = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<"))   # type: ignore[attr-defined]
    payload = cls.unpacker.pack(*[_value(rng, ch) for cnt, ch in fmt for _ in range(int(cnt or 1))])  # type: ignore[attr-defined]
    if truncate:
        payload = payload.rstrip(b"\0") or b"\0"
    mid = cls.id  # type: ignore[attr-defined]
    body = struct.pack("<BBBBBBBHB", 253, len(payload), 0, rng.randrange(2), rng.randrange(256), 3, 4,
                       mid & 0xFFFF, mid >> 16) + payload
    return bytearray(body + struct.pack("<H", mav.x25crc(body[1:] + bytes([cls.crc_extra])).crc))  # type: ignore[attr-defined]


def _same(a: mav.MAVLink_message, b: mav.MAVLink_message) -> bool:
    return (type(a) is type(b) and repr(a.to_dict()) == repr(b.to_dict()) and sorted(vars(a)) == sorted(vars(b))
            and a._msgbuf == b._msgbuf and a._payload == b._payload and type(a._payload) is type(b._payload)
            and a._crc == b._crc and vars(a._header) == vars(b._header) and a._signed == b._signed)


NUMERIC = [cls for cls in mav.mavlink_map.values() if mavlink_wire._numeric(cls)]


def test_most_messages_take_the_fast_path() -> None:
    assert len(NUMERIC) > 200
    for name in ("HIGHRES_IMU", "ATTITUDE_QUATERNION", "SET_ATTITUDE_TARGET", "DISTANCE_SENSOR"):
        assert mavlink_wire._spec(mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{name}")]) is not None


@pytest.mark.parametrize("cls", NUMERIC, ids=lambda c: c.msgname)
def test_decode_and_pack_equal_pymavlink(cls: type) -> None:
    rng = random.Random(cls.id)  # type: ignore[attr-defined]
    parser = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(6):
        frame = _frame(rng, cls, truncate=k % 2 == 0)
        ref, got = parser.decode(bytearray(frame)), mavlink_wire.decode(parser, bytearray(frame))
        assert _same(ref, got)
        sender = mav.MAVLink(None, srcSystem=rng.randrange(256), srcComponent=rng.randrange(256))
        sender.seq = rng.randrange(256)
        assert mavlink_wire.pack(ref, sender) == ref.pack(sender)
    frame[-1] ^= 0xFF
    with pytest.raises(mav.MAVError, match="CRC"):
        mavlink_wire.decode(parser, frame)


def test_parse_chunk_keeps_the_parsers_counters() -> None:
    sender = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = [mav.MAVLink_highres_imu_message(k, 0.5, 0.1, 9.8, 0.0, 0.0, 0.0, 0, 0, 0, 1000.0, 0, 1.0, 25.0,
                                              0x1A3F, 0).pack(sender) for k in range(3)]
    fast, ref = (mav.MAVLink(None, srcSystem=2, srcComponent=1) for _ in range(2))
    fast.robust_parsing = ref.robust_parsing = True
    bad = bytearray(frames[1])
    bad[-1] ^= 0xFF
    for data in (frames[0], bytes(bad), frames[2], frames[0] + frames[2]):
        got, want = mavlink_wire.parse_chunk(fast, data), ref.parse_buffer(data) or []
        assert [m.get_type() for m in got] == [m.get_type() for m in want]
        assert [m.to_dict() for m in got if m.get_type() != "BAD_DATA"] == \
            [m.to_dict() for m in want if m.get_type() != "BAD_DATA"]
    for counter in ("total_packets_received", "total_receive_errors", "total_bytes_received"):
        assert getattr(fast, counter) == getattr(ref, counter), counter


def _signing_sender() -> mav.MAVLink:
    sender = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    sender.signing.secret_key, sender.signing.sign_outgoing = bytes(range(32)), True
    sender.signing.link_id, sender.signing.timestamp = 1, 1000
    return sender


def test_signed_frames_use_pymavlink() -> None:
    msg = mav.MAVLink_attitude_message(1, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    fast, ref = _signing_sender(), _signing_sender()
    frame = mavlink_wire.pack(msg, fast)
    assert frame == msg.pack(ref) and frame[2] == mav.MAVLINK_IFLAG_SIGNED
    assert fast.signing.timestamp == ref.signing.timestamp == 1001
    receivers = [mav.MAVLink(None, srcSystem=2, srcComponent=1) for _ in range(2)]
    for r in receivers:
        r.signing.secret_key = bytes(range(32))
    got, want = mavlink_wire.decode(receivers[0], bytearray(frame)), receivers[1].decode(bytearray(frame))
    assert got.get_signed() and _same(got, want)
