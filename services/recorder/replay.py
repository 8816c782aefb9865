"""`contractflight replay FILE.mcap`: republish a recording into the bus, each message at
its recorded time (stack clock), on either transport:

- real time (a process on Zenoh): the first message goes out now, the others at their
  recorded offsets divided by ``--speed``;
- lockstep (``--lockstep --stack FILE``): the stack file's nodes in one process with the
  replay node feeding them at the recorded stack times, exactly (e.g. the recorded
  estimates and commands into a fresh MPC: the same setpoints come out).

By default every key of the recorded vehicle except ``health/*`` and ``cmd/*/reply`` (the
replaying bus has its own); ``--topic`` chooses. Keys are republished on the replaying
stack's vehicle (``--vehicle v2`` replays v1's flight as v2's).
"""
from __future__ import annotations

import argparse
import logging
import sys
from typing import Annotated, Any

import msgspec
from msgspec import Meta

from schemas.topics import match_key
from services.recorder.mcap_reader import recording_info
from services.runtime.local_network import key_matches
from services.runtime.node import Node, build_parser, run_node

log = logging.getLogger(__name__)

#: keys a replay leaves out unless asked for (the replaying stack has its own)
EXCLUDED = ("health/*", "cmd/*/reply")


class ReplayConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """file: the recording. topics: key suffix patterns to replay (empty: all but EXCLUDED).
    source_vehicle: whose keys to replay ("" = the recording's vehicle). speed: replay rate
    (real time = 1). recorded_times: publish at the recorded stack times (lockstep; else
    shifted to start now). delay_s: wait before the first message (for subscribers on a
    fresh Zenoh network to be known) [s]."""

    file: str = ""
    topics: list[str] = []
    source_vehicle: str = ""
    speed: Annotated[float, Meta(gt=0.0)] = 1.0
    recorded_times: bool = False
    delay_s: Annotated[float, Meta(ge=0.0)] = 0.0


def load_schedule(cfg: ReplayConfig) -> list[tuple[int, str, str, Any]]:
    """(recorded log time [ns], topic suffix, service, message) of what to replay, in order."""
    source = cfg.source_vehicle or recording_info(cfg.file).metadata.get("stack", {}).get("vehicle", "v1")
    keep = [f"cf/{source}/{t}" for t in cfg.topics] if cfg.topics else [f"cf/{source}/**"]
    drop = [] if cfg.topics else [f"cf/{source}/{t}" for t in EXCLUDED]
    out = []
    for rec in _recorded(cfg.file):
        key = rec.topic
        if not any(key_matches(p, key) for p in keep) or any(key_matches(p, key) for p in drop):
            continue
        parsed = match_key(key)
        if parsed is not None:
            out.append((rec.log_time_ns, parsed[1].suffix, parsed[2], rec.msg))
    return out


def _recorded(path: str):
    from services.recorder.mcap_reader import read_recording

    return (r for r in read_recording(path) if r.topic.startswith("cf/"))


class ReplayNode(Node):
    """Republish a recording's messages at their recorded times."""

    service = "replay"
    config_type = ReplayConfig

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("file", nargs="?", help="the recording (.mcap)")
        parser.add_argument("--topic", action="append", dest="topics", metavar="PATTERN",
                            help="key suffix pattern to replay (repeatable; default all but "
                                 + ", ".join(EXCLUDED) + ")")
        parser.add_argument("--from-vehicle", dest="source_vehicle", help="recorded vehicle to replay")
        parser.add_argument("--speed", type=float, help="replay rate, 1 = real time")
        parser.add_argument("--delay", type=float, dest="delay_s", help="seconds before the first message [s]")
        parser.add_argument("--lockstep", action="store_true",
                            help="run --stack's nodes in lockstep, fed at the recorded stack times")

    def setup(self) -> None:
        a, cfg = self.args, self.config
        self.config = cfg = msgspec.structs.replace(
            cfg, file=getattr(a, "file", None) or cfg.file, topics=getattr(a, "topics", None) or cfg.topics,
            source_vehicle=getattr(a, "source_vehicle", None) or cfg.source_vehicle,
            speed=getattr(a, "speed", None) or cfg.speed, recorded_times=cfg.recorded_times or self.lockstep,
            delay_s=getattr(a, "delay_s", None) or cfg.delay_s)
        self.schedule = load_schedule(cfg)
        self.sent = 0
        self._pubs: dict[tuple[str, str], Any] = {}
        if not self.schedule:
            self.log.warning("%s: nothing to replay", cfg.file)
            return
        first = self.schedule[0][0]
        now = self.clock.now_ns() + int(round(cfg.delay_s * 1e9))
        self._offset = 0 if cfg.recorded_times and first >= now else now - first
        self._i = 0
        self.at(self._when(first), self._publish_due)
        self.log.info("replaying %d messages of %s", len(self.schedule), cfg.file)

    def _when(self, log_time_ns: int) -> int:
        first = self.schedule[0][0]
        return first + self._offset + int(round((log_time_ns - first) / self.config.speed))

    def _publish_due(self, now_ns: int) -> None:
        """Every message due by now, then the next at its time (one timer at a time)."""
        while self._i < len(self.schedule) and self._when(self.schedule[self._i][0]) <= now_ns:
            _, suffix, service, msg = self.schedule[self._i]
            pub = self._pubs.get((suffix, service))
            if pub is None:
                pub = self._pubs[(suffix, service)] = self.publisher(suffix, service)
            pub.put(msg)
            self._i += 1
            self.sent += 1
        if self._i < len(self.schedule):
            self.at(self._when(self.schedule[self._i][0]), self._publish_due)
        else:
            self.log.info("replay done: %d messages", self.sent)
            self.health.flag("done")
            if not self.lockstep:   # a process ends with its recording
                self.stop()

    @property
    def done(self) -> bool:
        return self.sent == len(self.schedule)

    @property
    def end_ns(self) -> int:
        """Stack time of the last message."""
        return self._when(self.schedule[-1][0]) if self.schedule else self.clock.now_ns()


def replay_lockstep(stack_file: str, args: argparse.Namespace) -> int:
    """The stack's nodes plus the replay node, in lockstep, until the last message."""
    from services.runtime.lockstep import LockstepStack

    stack = LockstepStack.from_file(stack_file)
    node = ReplayNode(stack.stack, ReplayConfig(), args, clock=stack.clock)
    stack.add("replay", node)
    with stack:
        stack.run_until(node.end_ns + 1)
    print(f"replayed {node.sent} messages into {stack_file} in lockstep, to t = {stack.now_ns() / 1e9:.3f} s")
    return 0


def main(argv: list[str]) -> int:
    args = build_parser(ReplayNode).parse_args(argv)
    if not args.file:
        print("contractflight replay: give the recording file", file=sys.stderr)
        return 2
    if args.lockstep:
        if not args.stack:
            print("contractflight replay --lockstep: give --stack FILE (the nodes to feed)", file=sys.stderr)
            return 2
        return replay_lockstep(args.stack, args)
    return run_node(ReplayNode, argv)
