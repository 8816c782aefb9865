"""Test helper: write a PX4 ULog (.ulg) in its documented binary format (PX4 dev guide,
"ULog File Format"; pyulog reads it): a 16-byte header (magic "ULog" 01 12 35, version 1,
uint64 start [us]), then messages of uint16 size + uint8 type: the flag bits 'B' first,
one format 'F' per topic ("name:type field;..."), and in the data section an
add-logged 'A' (multi id, msg id, name) per topic and the data 'D' (msg id + the fields
packed little-endian in format order)."""
from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

_PACK = {"uint64_t": "Q", "float": "f", "uint8_t": "B"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


class ULogWriter:
    """``topic(name, fields)`` with fields [(type, name)] (type "float[4]" for arrays),
    then ``write(name, values)`` (values flattened, timestamp first); ``save(path)``."""

    def __init__(self) -> None:
        self._formats: list[bytes] = []
        self._topics: dict[str, tuple[int, str]] = {}
        self._data: list[bytes] = []

    def topic(self, name: str, fields: Sequence[tuple[str, str]]) -> None:
        spec = "".join(f"{t} {n};" for t, n in fields)
        self._formats.append(_msg("F", f"{name}:{spec}".encode()))
        pack = ""
        for t, _ in fields:
            base, _, count = t.partition("[")
            pack += _PACK[base] * (int(count[:-1]) if count else 1)
        msg_id = len(self._topics)
        self._topics[name] = (msg_id, "<" + pack)
        self._data.append(_msg("A", struct.pack("<BH", 0, msg_id) + name.encode()))

    def write(self, name: str, values: Sequence[float]) -> None:
        msg_id, pack = self._topics[name]
        self._data.append(_msg("D", struct.pack("<H", msg_id) + struct.pack(pack, *values)))

    def save(self, path: str | Path) -> None:
        header = b"ULog\x01\x12\x35" + struct.pack("<BQ", 1, 0)
        flags = _msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
        Path(path).write_bytes(header + flags + b"".join(self._formats) + b"".join(self._data))
