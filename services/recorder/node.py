"""`contractflight record`: the recorder Node. Every message of the vehicle's keys (or of
the configured topics) to a new MCAP file (services/recorder/mcap_writer.py), live on
Zenoh or as a node of a lockstep stack; a stack file with ``record = true`` runs one with
every flight (the launcher as a process, LockstepStack as a node).

Each message is written on the recorder's worker in arrival order, stamped with the stack
clock at arrival (``log_time``) and its own ``stamp_ns`` (``publish_time``). The open
chunk is cut and fsync'd every ``flush_period_s``; a kill -9 loses at most that chunk.
"""
from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import msgspec
from msgspec import Meta

from schemas.messages import Message
from services.recorder.mcap_writer import DEFAULT_CHUNK_BYTES, RecordingWriter, create_file, new_recording_path
from services.recorder.stack_metadata import reference_of, stack_metadata
from services.runtime.local_network import key_matches
from services.runtime.node import Node, run_node

log = logging.getLogger(__name__)

#: messages waiting for the recorder's worker before the oldest is dropped (and counted)
QUEUE = 8192


class RecordConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """out: recording file to create ("" = a new ``<vehicle>-<UTC>-<n>.mcap`` in out_dir).
    out_dir: directory of new recordings (relative to the working directory).
    topics: what to record, each a key suffix pattern under ``cf/<vehicle>/`` ("control/*",
    "health/**") or a full key expression ("cf/**": every vehicle); empty = every key of
    the vehicle. duration_s: stop after [s of stack time] (0 = until stopped).
    chunk_bytes: uncompressed size of a chunk [bytes]. flush_period_s: the open chunk is
    written and fsync'd at least this often [s]. foxglove: also write the Foxglove
    well-known views (poses, frames, images); images: include camera images in them.
    """

    out: str = ""
    out_dir: str = "recordings"
    topics: list[str] = []
    duration_s: Annotated[float, Meta(ge=0.0)] = 0.0
    chunk_bytes: Annotated[int, Meta(ge=1024)] = DEFAULT_CHUNK_BYTES
    flush_period_s: Annotated[float, Meta(gt=0.0)] = 1.0
    foxglove: bool = True
    images: bool = True


def tap_patterns(vehicle: str, topics: list[str]) -> tuple[list[str], list[str]]:
    """(key expressions to tap, key expressions to keep) of a topic selection."""
    keep = [t if t.startswith("cf/") else f"cf/{vehicle}/{t}" for t in topics]
    other = sorted({k for k in keep if not k.startswith(f"cf/{vehicle}/")})
    if any(k in ("cf/**", "**") for k in other):
        return ["cf/**"], keep
    return [f"cf/{vehicle}/**", *other], keep


def add_selection_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    """--topic and --no-images, for the recorder and the live view."""
    parser.add_argument("--topic", action="append", dest="topics", metavar="PATTERN",
                        help=f"key suffix pattern or full key expression to {verb} (repeatable; "
                             "default every key of the vehicle)")
    parser.add_argument("--no-images", action="store_true", help="no camera images in the Foxglove views")


def tap_selected(node: Node, topics: list[str], on_message: Callable[[str, Message], None],
                 on_drop: Callable[[], None] | None = None) -> None:
    """``on_message(key, msg)`` on ``node``'s worker, in arrival order, for every message of
    the selected topics (a queue of QUEUE messages whose oldest is dropped when full)."""
    taps, keep = tap_patterns(node.vehicle, topics)

    def deliver(item: tuple[str, Message]) -> None:
        if not keep or any(key_matches(p, item[0]) for p in keep):
            on_message(*item)

    push = node.input_queue(deliver, maxlen=QUEUE, on_drop=on_drop)
    for pattern in taps:
        node.bus.tap_all(lambda key, msg: push((key, msg)), pattern)


class RecorderNode(Node):
    """Record bus topics to an MCAP file (every key of the vehicle by default)."""

    service = "record"
    config_type = RecordConfig

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--out", help="recording file to create (default: a new file in --out-dir)")
        parser.add_argument("--out-dir", help="directory of new recordings (default: the stack's "
                                              "record_dir, else ./recordings)")
        parser.add_argument("--duration", type=float, help="seconds to record (default until stopped) [s]")
        add_selection_arguments(parser, "record")

    def setup(self) -> None:
        a = self.args
        cfg = self.config
        out = getattr(a, "out", None) or cfg.out
        out_dir = getattr(a, "out_dir", None) or (self.stack.record_dir if self.stack.record else cfg.out_dir)
        topics = getattr(a, "topics", None) or cfg.topics
        duration = getattr(a, "duration", None) or cfg.duration_s
        images = cfg.images and not getattr(a, "no_images", False)
        path, stream = (Path(out), create_file(out)) if out else new_recording_path(out_dir, self.vehicle)
        self.path = path
        metadata = stack_metadata(self.stack, getattr(a, "stack", None))
        self.writer = RecordingWriter(stream, path, cfg.chunk_bytes, cfg.foxglove, images, reference_of(metadata))
        for name, data in metadata.items():
            self.writer.metadata(name, data)
        tap_selected(self, topics, self._on_message, self._dropped)
        self.every(cfg.flush_period_s, lambda now: self.writer.flush())
        if duration > 0:
            self.at(self.clock.now_ns() + int(round(duration * 1e9)), lambda now: self.stop())
        self.log.info("recording %s to %s", ", ".join(topics) or f"cf/{self.vehicle}/**", path)

    def _on_message(self, key: str, msg: Message) -> None:
        self.stats.counter(key, "in").count += 1
        self.writer.write(key, msg, self.clock.now_ns())

    def _dropped(self) -> None:
        self.health.flag("record_queue_full")
        self.ratelog.warning("drop", "recorder queue full: oldest message dropped")

    def teardown(self) -> None:
        self.writer.close()
        self.log.info("wrote %d messages to %s", self.writer.count, self.path)


def main(argv: list[str]) -> int:
    return run_node(RecorderNode, argv)
