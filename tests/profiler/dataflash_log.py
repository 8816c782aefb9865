"""Test helper: write an ArduPilot DataFlash (.bin) log in the documented binary format
(ArduPilot dev docs, "Onboard log format"; pymavlink DFReader.py reads it): every message
is 0xA3 0x95, a type byte and the fields packed little-endian by the type's FMT format
string. FMT (type 128, 89 bytes: Type B, Length B, Name n, Format N, Columns Z) describes
every type, itself first. The types written carry ArduPilot's names and columns (ATT,
XKF1, RFND); every value is a float ('f') after the uint64 TimeUS ('Q')."""
from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

HEAD = b"\xa3\x95"
FMT_TYPE = 128
_STRUCT = {"B": "B", "Q": "Q", "f": "f", "n": "4s", "N": "16s", "Z": "64s"}


class DataFlashWriter:
    """``define(name, columns, format)`` then ``write(name, values)``; ``save(path)``."""

    def __init__(self) -> None:
        self._types: dict[str, tuple[int, str]] = {}
        self._data = bytearray()
        self._define("FMT", FMT_TYPE, "BBnNZ", "Type,Length,Name,Format,Columns")

    def _define(self, name: str, type_id: int, fmt: str, columns: str) -> None:
        self._types[name] = (type_id, "<" + "".join(_STRUCT[c] for c in fmt))
        length = 3 + struct.calcsize(self._types[name][1])
        self.write("FMT", [type_id, length, name.encode(), fmt.encode(), columns.encode()])

    def define(self, name: str, columns: Sequence[str], fmt: str) -> None:
        self._define(name, FMT_TYPE + 1 + len(self._types), fmt, ",".join(columns))

    def write(self, name: str, values: Sequence) -> None:
        type_id, st = self._types[name]
        self._data += HEAD + bytes([type_id]) + struct.pack(st, *values)

    def save(self, path: str | Path) -> None:
        Path(path).write_bytes(bytes(self._data))
