"""`contractflight record`: capture frames, CameraInfo, IMU, attitude, range and truth
from the bus into a data set file (services/profiler/dataset.py) that `contractflight profile`
replays."""
from __future__ import annotations

from collections.abc import Callable

import msgspec

from schemas.messages import Message
from services.profiler.dataset import DatasetWriter
from services.runtime.node import Node, run_node

RECORDED = ("sim/camera", "sim/camera_info", "camera/frame", "camera/info", "fcu/imu",
            "fcu/attitude", "fcu/range", "sim/truth")


class RecordConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """out: data set file. topics: key suffixes to record. duration_s: stop after [s] (0 = until stopped)."""

    out: str = "flight.cfrec"
    topics: list[str] = msgspec.field(default_factory=lambda: list(RECORDED))
    duration_s: float = 0.0


class RecordNode(Node):
    """Record bus topics to a data set file."""

    service = "record"
    config_type = RecordConfig

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--out", help="data set file to write (overrides config)")
        parser.add_argument("--duration", type=float, help="seconds to record (overrides config)")

    def setup(self) -> None:
        out = getattr(self.args, "out", None) or self.config.out
        duration = getattr(self.args, "duration", None) or self.config.duration_s
        self.writer = DatasetWriter(out)
        for topic in self.config.topics:
            self.subscribe(topic, self._writer_of(topic), maxlen=256)
        self.every(1.0, lambda now: self.writer.flush())
        if duration > 0:
            self.at(self.clock.now_ns() + int(duration * 1e9), lambda now: self.stop())
        self.log.info("recording %s to %s", ", ".join(self.config.topics), out)

    def _writer_of(self, topic: str) -> Callable[[Message], None]:
        return lambda msg: self.writer.write(topic, msg)

    def teardown(self) -> None:
        self.writer.close()
        self.log.info("wrote %d messages", self.writer.count)


def main(argv: list[str]) -> int:
    return run_node(RecordNode, argv)
