"""Reading a recording back (services/recorder/mcap_writer.py), including one cut short by
a crash: the records are read in file order and reading stops cleanly at a torn tail
(the chunk that was being written), which ``RecordingInfo.truncated`` reports.

Messages of the project's own channels decode to the bus's Structs; Foxglove view
channels decode to services/recorder/foxglove_form.py's Structs.
"""
from __future__ import annotations

import logging
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec

from services.recorder import foxglove_form, json_form
from services.runtime.local_network import key_matches

log = logging.getLogger(__name__)

_WELL_KNOWN = {foxglove_form.schema_name(t): t for t in foxglove_form.WELL_KNOWN}


class RecordingError(ValueError):
    """A file that is not a recording (bad magic, unknown schema)."""


class Recorded(msgspec.Struct, kw_only=True):
    """One message of a recording. topic: the channel (a bus key or a Foxglove view);
    log_time_ns: when the recorder got it (stack clock); publish_time_ns: its stamp_ns."""

    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    msg: Any


class ChannelInfo(msgspec.Struct, kw_only=True):
    topic: str
    schema: str
    schema_encoding: str
    message_encoding: str
    count: int = 0
    first_ns: int = 0
    last_ns: int = 0


class RecordingInfo(msgspec.Struct, kw_only=True):
    """What a recording holds. truncated: the file ends without its summary (the recorder
    was killed); the torn tail was not read."""

    path: str
    profile: str
    channels: dict[str, ChannelInfo]
    metadata: dict[str, dict[str, str]]
    messages: int
    truncated: bool
    start_ns: int
    end_ns: int


def decoder_of(schema_name: str) -> type:
    if schema_name.startswith(json_form.SCHEMA_PREFIX):
        return json_form.TYPES[schema_name[len(json_form.SCHEMA_PREFIX):]]
    if schema_name in _WELL_KNOWN:
        return _WELL_KNOWN[schema_name]
    raise RecordingError(f"unknown schema {schema_name!r}")


def decode_message(schema_name: str, data: bytes) -> Any:
    """The Struct a channel message stands for."""
    t = decoder_of(schema_name)
    if schema_name in _WELL_KNOWN:
        return msgspec.json.decode(data, type=t)
    return json_form.decode(t, data)


class _Scan:
    """One pass over the records of a file."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        self.schemas: dict[int, Any] = {}
        self.channels: dict[int, Any] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.profile = ""
        self.truncated = True

    def records(self) -> Iterator[Any]:
        from mcap import records as r
        from mcap.exceptions import McapError
        from mcap.stream_reader import StreamReader

        with open(self.path, "rb") as f:
            try:
                for rec in StreamReader(f, record_size_limit=1 << 31).records:
                    if isinstance(rec, r.Header):
                        self.profile = rec.profile
                    elif isinstance(rec, r.Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, r.Channel):
                        self.channels[rec.id] = rec
                    elif isinstance(rec, r.Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
                    elif isinstance(rec, r.Footer):
                        self.truncated = False
                    elif isinstance(rec, r.Message):
                        yield rec
            except McapError as e:
                if "magic" in str(e) and not self.schemas and not self.profile:
                    raise RecordingError(f"{self.path}: not an MCAP file ({e})") from None
                log.warning("%s: ends early (%s); read up to the last whole chunk", self.path, e)
            except (struct.error, zlib.error, ValueError, EOFError) as e:
                log.warning("%s: torn tail (%r); read up to the last whole chunk", self.path, e)


def read_recording(path: str | Path, topics: list[str] | None = None, decode: bool = True) -> Iterator[Recorded]:
    """The messages of a recording in file order (``topics``: key expressions to keep)."""
    scan = _Scan(path)
    for rec in scan.records():
        ch = scan.channels[rec.channel_id]
        if topics and not any(key_matches(p, ch.topic) for p in topics):
            continue
        schema = scan.schemas[ch.schema_id].name if ch.schema_id else ""
        yield Recorded(topic=ch.topic, schema=schema, log_time_ns=rec.log_time, publish_time_ns=rec.publish_time,
                       sequence=rec.sequence, msg=decode_message(schema, rec.data) if decode else rec.data)


def recording_info(path: str | Path) -> RecordingInfo:
    """Channels (with counts and time spans), metadata and whether the file was cut."""
    scan = _Scan(path)
    counts: dict[int, ChannelInfo] = {}
    n, start, end = 0, 0, 0
    for rec in scan.records():
        info = counts.get(rec.channel_id)
        if info is None:
            ch = scan.channels[rec.channel_id]
            sc = scan.schemas.get(ch.schema_id)
            info = counts[rec.channel_id] = ChannelInfo(
                topic=ch.topic, schema=sc.name if sc else "", schema_encoding=sc.encoding if sc else "",
                message_encoding=ch.message_encoding, first_ns=rec.log_time)
        info.count += 1
        info.last_ns = rec.log_time
        start = rec.log_time if n == 0 else min(start, rec.log_time)
        end = max(end, rec.log_time)
        n += 1
    return RecordingInfo(path=str(path), profile=scan.profile, channels={c.topic: c for c in counts.values()},
                         metadata=scan.metadata, messages=n, truncated=scan.truncated, start_ns=start, end_ns=end)


def bus_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[str, Any]]:
    """(bus key, message) of the project's own channels, in file order (no Foxglove views)."""
    for r in read_recording(path, topics):
        if r.schema.startswith(json_form.SCHEMA_PREFIX):
            yield r.topic, r.msg
