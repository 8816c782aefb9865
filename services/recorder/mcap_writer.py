"""The recording file: MCAP, chunked and compressed, crash-safe (docs/recording.md).

- a new file never replaces an old one: it is created exclusively (``open(..., "xb")``),
  named ``<vehicle>-<UTC time>-<counter>.mcap`` in a directory;
- every chunk reaches the disk whole: after a chunk is written the file is flushed and
  fsync'd, and ``flush`` (called every ``flush_period_s`` by the recorder) cuts the open
  chunk, so a kill -9 loses at most the open chunk;
- channels: one per bus key (``cf/v1/control/setpoint``), JSON with the JSON Schema of its
  message type (services/recorder/json_form.py), plus the Foxglove well-known views
  (``foxglove/v1/...``, services/recorder/foxglove_form.py).

Header profile ``contractflight``; each channel's metadata names the message type.
"""
from __future__ import annotations

import datetime
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from schemas.messages import Message
from services.recorder.channel_form import ChannelEncoder

log = logging.getLogger(__name__)

PROFILE = "contractflight"
#: uncompressed bytes of a chunk before it is written [bytes]
DEFAULT_CHUNK_BYTES = 1 << 20


class RecordingExists(FileExistsError):
    """The named recording file exists already (it is never overwritten)."""


def new_recording_path(directory: str | Path, vehicle: str,
                       now: datetime.datetime | None = None) -> tuple[Path, IO[bytes]]:
    """Create (exclusively) a new recording file in ``directory``: (path, open binary file)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    stamp = (now or datetime.datetime.now(datetime.UTC)).strftime("%Y%m%dT%H%M%SZ")
    for counter in range(10_000):
        path = directory / f"{vehicle}-{stamp}-{counter:03d}.mcap"
        try:
            return path, path.open("xb")
        except FileExistsError:
            continue
    raise RecordingExists(f"{directory}: 10000 recordings named {vehicle}-{stamp}-*.mcap")


def create_file(path: str | Path) -> IO[bytes]:
    """Open a named recording file, exclusively; RecordingExists if it is there."""
    try:
        return Path(path).open("xb")
    except FileExistsError:
        raise RecordingExists(f"{path}: exists; a recording never overwrites a file") from None


class RecordingWriter:
    """Messages of the bus to one MCAP file (see the module doc)."""

    def __init__(self, stream: IO[bytes], path: str | Path = "", chunk_bytes: int = DEFAULT_CHUNK_BYTES,
                 foxglove: bool = True, images: bool = True, reference: Callable[[float], Any] | None = None,
                 compression: str = "zstd") -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self._f = stream
        self._writer = Writer(stream, chunk_size=chunk_bytes,
                              compression=CompressionType.ZSTD if compression == "zstd" else CompressionType.NONE)
        self.chunks_synced = 0
        self.count = 0
        self.durable = 0        # messages on the disk (written in whole chunks and fsync'd)
        self._writer.start(profile=PROFILE, library="contractflight")
        self._sync()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._encoder = ChannelEncoder(foxglove, images, reference)
        self.closed = False

    # ---- channels -----------------------------------------------------------------------
    def _schema(self, name: str, data: bytes) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            sid = self._schemas[name] = self._writer.register_schema(name, "jsonschema", data)
        return sid

    def _channel(self, topic: str, schema_name: str, schema: bytes, metadata: dict[str, str]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schema(schema_name, schema)
            cid = self._channels[topic] = self._writer.register_channel(topic, "json", sid, metadata)
        return cid

    # ---- messages -----------------------------------------------------------------------
    def write(self, key: str, msg: Message, log_time_ns: int) -> None:
        """One bus message received at ``log_time_ns`` (stack clock) on ``key``; also its
        Foxglove views."""
        for c in self._encoder.encode(key, msg):
            cid = self._channel(c.topic, c.schema_name, c.schema, c.metadata)
            self._add(cid, log_time_ns, c.data, msg.stamp_ns, msg.seq)

    def _add(self, cid: int, log_time_ns: int, data: bytes, publish_ns: int, seq: int) -> None:
        before = self._f.tell()
        self._writer.add_message(cid, log_time=max(0, log_time_ns), data=data,
                                 publish_time=max(0, publish_ns), sequence=seq & 0xFFFFFFFF)
        self.count += 1
        if self._f.tell() != before:   # a chunk was written: make it durable
            self._sync()

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (e.g. the stack file), written and synced at once."""
        self._writer.add_metadata(name, data)
        self._sync()

    def flush(self) -> None:
        """Cut the open chunk and make everything written so far durable."""
        self._writer.flush()
        self._sync()

    def _sync(self) -> None:
        self._f.flush()
        os.fsync(self._f.fileno())
        self.chunks_synced += 1
        self.durable = self.count

    def close(self) -> None:
        """Write the summary (indexes, statistics) and close the file."""
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
        self._sync()
        self._f.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
