"""Data set file: a stream of bus messages (frames, IMU, attitude, range, truth).

Format: the 8-byte magic ``CFREC1\\n\\0`` then records, each a 4-byte little-endian length
and a msgspec-MessagePack ``Record`` (topic suffix, message-type name, encoded message).
One file is one flight. ``read_records`` stops cleanly at a truncated tail (a recording
cut by Ctrl-C) and counts undecodable records instead of failing.
"""
from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import msgspec

from schemas import messages as m
from schemas.codec import DecodeError, codec_for

log = logging.getLogger(__name__)

MAGIC = b"CFREC1\n\0"
_TYPES = {t.__name__: t for t in m.ALL_MESSAGES}


class Record(msgspec.Struct, array_like=True):
    """topic: key suffix (``camera/frame``); type_name: message Struct name; payload: msgpack."""

    topic: str
    type_name: str
    payload: bytes


_ENC = msgspec.msgpack.Encoder()
_DEC = msgspec.msgpack.Decoder(Record)


class DatasetWriter:
    """Appends messages to a data set file. Use as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._f: BinaryIO = self.path.open("wb")
        self._f.write(MAGIC)
        self.count = 0

    def write(self, topic: str, msg: m.Message) -> None:
        payload = codec_for(type(msg)).encode(msg)
        rec = _ENC.encode(Record(topic, type(msg).__name__, payload))
        self._f.write(struct.pack("<I", len(rec)))
        self._f.write(rec)
        self.count += 1

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DatasetError(ValueError):
    """A file that is not a data set."""


def read_records(path: str | Path) -> Iterator[tuple[str, m.Message]]:
    """(topic suffix, decoded message) in file order."""
    path = Path(path)
    bad = 0
    with path.open("rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise DatasetError(f"{path}: not a contractflight data set (bad magic)")
        while True:
            head = f.read(4)
            if len(head) < 4:
                break
            (n,) = struct.unpack("<I", head)
            body = f.read(n)
            if len(body) < n:
                log.warning("%s: truncated last record ignored", path)
                break
            try:
                rec = _DEC.decode(body)
                yield rec.topic, codec_for(_TYPES[rec.type_name]).decode(rec.payload)
            except (msgspec.DecodeError, msgspec.ValidationError, KeyError, DecodeError):
                bad += 1
    if bad:
        log.warning("%s: %d undecodable records skipped", path, bad)
