"""A .tlog of the bridge's MAVLink link (adapter: a file), the format pymavlink, MAVProxy,
MAVExplorer and QGroundControl read: per frame, an 8-byte big-endian time [us since 1970]
then the frame's bytes as they went over the link (signature included).

A file is never overwritten: the name is created exclusively (``open(..., "xb")``) and a
taken name gets ``-1``, ``-2``, ... before its suffix; ``{time}`` in the configured path
becomes the UTC start time (``20261215T214700Z``). The file is flushed every
``flush_period_s`` and fsynced on close, so a kill -9 loses at most that much.
Thread-safe (frames we send may be written from any thread).
"""
from __future__ import annotations

import logging
import os
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

log = logging.getLogger(__name__)

#: the time field of a .tlog record (pymavlink mavlogfile: ">Q", usec since 1970)
TIME_FIELD = struct.Struct(">Q")
FLUSH_PERIOD_S = 1.0


def exclusive_file(pattern: str, now_s: float | None = None) -> tuple[Path, BinaryIO]:
    """Create a new file from ``pattern`` (``{time}`` = UTC start time), never an existing
    one: ``name.tlog``, else ``name-1.tlog``, ``name-2.tlog``, ... (OSError if the
    directory cannot be written)."""
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if now_s is None else now_s))
    base = Path(os.path.expanduser(pattern.replace("{time}", stamp)))
    base.parent.mkdir(parents=True, exist_ok=True)
    for n in range(10_000):
        path = base if n == 0 else base.with_name(f"{base.stem}-{n}{base.suffix}")
        try:
            return path, open(path, "xb")
        except FileExistsError:
            continue
    raise FileExistsError(f"no free name for {base} after 10000 tries")


class TlogWriter:
    """See the module doc. ``unix_us`` gives the record time (default: the wall clock)."""

    def __init__(self, pattern: str, unix_us: Callable[[], int] | None = None,
                 flush_period_s: float = FLUSH_PERIOD_S) -> None:
        self.path, self._f = exclusive_file(pattern)
        self._unix_us = unix_us or (lambda: time.time_ns() // 1000)
        self._lock = threading.Lock()
        self._flush_period_ns = int(flush_period_s * 1e9)
        self._next_flush = time.monotonic_ns() + self._flush_period_ns
        self.frames = 0
        log.info("MAVLink .tlog: %s", self.path)

    def write(self, frame: bytes) -> None:
        """One frame, stamped now."""
        with self._lock:
            if self._f.closed:
                return
            self._f.write(TIME_FIELD.pack(self._unix_us()) + bytes(frame))
            self.frames += 1
            now = time.monotonic_ns()
            if now >= self._next_flush:
                self._next_flush = now + self._flush_period_ns
                self._f.flush()

    def close(self) -> None:
        with self._lock:
            if self._f.closed:
                return
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
