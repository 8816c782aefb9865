"""MAVLink 2 frames of pymavlink's numeric messages, packed and decoded byte for byte as
pymavlink 2.4 does it, without its per-frame header and checksum objects (the lockstep
stack moves ~400 frames per stack second; pymavlink's own path was a fifth of its time).

Wire rules (MAVLink 2, mavlink.io "Serialization"): header = 0xFD, payload length,
incompat flags, compat flags, seq, sysid, compid, msgid (24 bit LE); the payload is the
fields in wire order (largest type first, as ``ordered_fieldnames``) with trailing zero
bytes stripped (at least one byte kept); CRC-16/MCRF4XX over header[1:] + payload +
CRC_EXTRA, little endian. Only unsigned MAVLink 2 frames of messages without char fields
(ardupilotmega dialect) take this path; anything else (signing, MAVLink 1, strings, unknown
ids, a bad length or CRC) goes through pymavlink unchanged, so its errors stay its own.

``parse_chunk``: a chunk that holds exactly one whole MAVLink 2 frame (what one datagram or
one in-process pipe write carries) while the parser holds no partial frame is decoded at
once, with the parser's counters kept as ``parse_char`` keeps them (MAVLink 2 framing: 0xFD,
payload length, incompat flags; 10 header + payload + 2 CRC [+ 13 signature] bytes; an
unknown incompat flag is bad data). Anything else takes ``parse_buffer``.
"""
from __future__ import annotations

import operator
import struct
import sys
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

try:
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx

    def crc16(buf: bytes) -> int:
        """CRC-16/MCRF4XX of buf (seed 0xFFFF), MAVLink's X.25 checksum."""
        return _mcrf4xx(buf, 0xFFFF)
except ImportError:  # pymavlink's pure-Python checksum: the same value, slower
    def crc16(buf: bytes) -> int:
        """CRC-16/MCRF4XX of buf (seed 0xFFFF), MAVLink's X.25 checksum."""
        return mav.x25crc(buf).crc

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_HEADER_LEN = 10


class _Spec:
    """What packing and decoding one message class needs, computed once."""

    __slots__ = ("cls", "msg_id", "extra", "unpacker", "size", "values", "fields")

    def __init__(self, cls: Any) -> None:
        self.cls, self.msg_id = cls, cls.id
        self.extra = bytes((cls.crc_extra,))
        self.unpacker, self.size = cls.unpacker, cls.unpacker.size
        names, lens = cls.ordered_fieldnames, cls.array_lengths
        one = operator.attrgetter(*names)
        getter: Callable[[Any], tuple] = one if len(names) > 1 else (lambda m: (one(m),))
        values: Callable[[Any], Sequence[Any]]
        if any(lens):
            def values(m: Any) -> list[Any]:   # arrays flattened, element by element
                out: list[Any] = []
                for v, n in zip(getter(m), lens, strict=True):
                    if n:
                        out.extend(v[i] for i in range(n))
                    else:
                        out.append(v)
                return out
        else:
            values = getter
        self.values = values
        self.fields = _fields_from_wire(cls)


def _fields_from_wire(cls: Any) -> Callable[[tuple], Sequence[Any]]:
    """The unpacked wire tuple -> the constructor's arguments (pymavlink's decode order)."""
    orders, lens = cls.orders, cls.lengths
    if sum(lens) == len(lens):
        pick = operator.itemgetter(*orders)
        return pick if len(orders) > 1 else (lambda t: (pick(t),))
    starts = [sum(lens[:o]) for o in orders]
    spans = [(s, lens[o]) for s, o in zip(starts, orders, strict=True)]
    return lambda t: [t[s] if n == 1 else list(t[s:s + n]) for s, n in spans]


def _numeric(cls: Any) -> bool:
    return b"s" not in bytes(cls.native_format) and "s" not in cls.unpacker.format


_SPECS: dict[type, _Spec | None] = {}


def _spec(cls: type | None) -> _Spec | None:
    """The spec of an ardupilotmega message class (None: pymavlink's own path)."""
    try:
        return _SPECS[cls]  # type: ignore[index]
    except KeyError:
        ok = cls is not None and mav.mavlink_map.get(getattr(cls, "id", None)) is cls and _numeric(cls)
        spec = _SPECS[cls] = _Spec(cls) if ok else None  # type: ignore[index]
        return spec


def pack(msg: Any, parser: Any) -> bytes:
    """The frame ``msg.pack(parser)`` gives (seq, sysid, compid of the parser; seq is not
    advanced, as pymavlink's pack does not). The message object itself is not touched."""
    spec = _spec(type(msg))
    if spec is None or parser.signing.sign_outgoing:
        return bytes(msg.pack(parser))
    payload = spec.unpacker.pack(*spec.values(msg)).rstrip(b"\0") or b"\0"
    mid = spec.msg_id
    head = _HEADER.pack(253, len(payload), 0, 0, parser.seq, parser.srcSystem, parser.srcComponent,
                        mid & 0xFFFF, mid >> 16)
    body = head + payload
    return body + _CRC.pack(crc16(body[1:] + spec.extra))


def decode(parser: Any, frame: bytearray) -> Any:
    """``parser.decode(frame)`` for one whole frame: the same message object (fields,
    _header, _msgbuf, _payload, _crc, _signed), raising pymavlink's MAVError on bad data."""
    n = len(frame)
    if (n < _HEADER_LEN + 2 or frame[0] != 253 or frame[2] != 0 or parser.signing.secret_key is not None
            or type(parser) is not mav.MAVLink):
        return parser.decode(frame)
    _, mlen, _, compat, seq, sysid, compid, lo, hi = _HEADER.unpack_from(frame)
    mid = lo | (hi << 16)
    spec = _spec(mav.mavlink_map.get(mid))
    if spec is None or mlen != n - _HEADER_LEN - 2:
        return parser.decode(frame)
    crc = frame[n - 2] | (frame[n - 1] << 8)
    if crc != crc16(bytes(frame[1:n - 2]) + spec.extra):
        return parser.decode(frame)      # pymavlink's own error (or MAVLINK_IGNORE_CRC)
    payload = bytes(frame[_HEADER_LEN:n - 2])
    if mlen < spec.size:
        payload += bytes(spec.size - mlen)
    m = spec.cls(*spec.fields(spec.unpacker.unpack(payload[:spec.size])))
    m._signed = False
    m._msgbuf = frame
    m._payload = frame[6:n - 2]
    m._crc = crc
    m._header = mav.MAVLink_header(mid, 0, compat, mlen, seq, sysid, compid)
    return m


def parse_chunk(parser: Any, data: bytes) -> list[Any]:
    """The messages in ``data`` (BAD_DATA ones included, as robust parsing gives them)."""
    n = len(data)
    dialect = sys.modules[type(parser).__module__]   # the parser's dialect (its MAVError, bad data)
    if (n >= _HEADER_LEN + 2 and data[0] == dialect.PROTOCOL_MARKER_V2 and parser.robust_parsing
            and parser.callback is None and len(parser.buf) == parser.buf_index
            and data[2] in (0, dialect.MAVLINK_IFLAG_SIGNED)
            and n == _HEADER_LEN + 2 + data[1] + (dialect.MAVLINK_SIGNATURE_BLOCK_LEN if data[2] else 0)):
        parser.total_bytes_received += n
        parser.have_prefix_error = False
        parser.expected_length = _HEADER_LEN + 2
        frame = bytearray(data)
        try:
            m = decode(parser, frame)
        except dialect.MAVError as reason:
            m = dialect.MAVLink_bad_data(frame, reason.message)
            parser.total_receive_errors += 1
        parser.total_packets_received += 1
        return [m]
    return parser.parse_buffer(data) or []
