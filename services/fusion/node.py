"""Fusion node: the wiring of FusionCore to the bus (DESIGN.md §1, the report's Fig. 10).

in:  fcu/imu (FIFO), fcu/attitude (FIFO), fcu/range (FIFO), vo/estimate (FIFO: every
     estimate counts, late and out-of-order ones too)
out: state/estimate (kind="frame", one per fused VO estimate, stamp = t_s,k),
     state/current (kind="current", every control_period_s)
Health flags: vo_gap, vo_lost, nis_high, imu_stale, not_initialised, vo_covariance_dishonest.
Command verb "reinit" re-initialises the filter; "counts" answers the core's counters as JSON
(re-initialisations, range readings fused / gated / dropped, ...).
"""
from __future__ import annotations

import json

from schemas import AttitudeSample, Command, ImuSample, RangeSample, StateEstimate, VoEstimate
from schemas.profile import load_profile
from schemas.topics import topic_for
from services.fusion.config import FusionConfig
from services.fusion.core import FusionCore
from services.runtime.node import Node, run_node

FLAGS = ("vo_gap", "vo_lost", "nis_high", "imu_stale", "not_initialised", "vo_covariance_dishonest")
IMU_QUEUE = 512  # 2 s of 250 Hz IMU


class FusionNode(Node):
    """UKF state fusion of IMU, attitude, range finder and delayed VO estimates."""

    service = "fusion"
    config_type = FusionConfig

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--profile", metavar="FILE",
                            help="contract profile (overrides the config's `profile`)")

    def setup(self) -> None:
        profile = load_profile(getattr(self.args, "profile", None) or self.config.profile)
        self.core = FusionCore(self.config, profile)
        self.pub_frame = self.publisher(StateEstimate)
        self.pub_now = self.publisher(topic_for("state/current"))
        self.subscribe(AttitudeSample, self.core.on_attitude, maxlen=IMU_QUEUE)
        self.subscribe(ImuSample, self.on_imu, maxlen=IMU_QUEUE)
        self.subscribe(RangeSample, self.on_range)
        self.subscribe(VoEstimate, self.on_vo)
        self.every(self.config.control_period_s, self.tick)
        self.every(1.0, self.report)

    def on_imu(self, msg: ImuSample) -> None:
        self._publish(self.core.on_imu(msg))

    def on_range(self, msg: RangeSample) -> None:
        self._publish(self.core.on_range(msg))

    def on_vo(self, msg: VoEstimate) -> None:
        """The frame estimate goes out before the later measurements are re-fused."""
        for frames in self.core.on_vo_steps(msg):
            self._publish(frames)

    def _publish(self, frames: list[StateEstimate]) -> None:
        for est in frames:
            self.pub_frame.put(est)

    def tick(self, now_ns: int) -> None:
        if not self.pub_now.matched:   # nobody reads state/current: skip the propagation
            return
        est = self.core.current(now_ns)
        if est is not None:
            self.pub_now.put(est)

    def report(self, now_ns: int) -> None:
        status = self.core.status(now_ns)
        for name in FLAGS:
            self.health.flag(name, name in status.flags)
        dropped = {k: v for k, v in status.counts.items() if v and k not in ("initialised", "rolled_back")}
        if dropped:
            self.ratelog.info("counts", "fusion counts: %s", dropped)

    def on_command(self, cmd: Command) -> tuple[bool, str] | None:
        if cmd.verb == "reinit":
            self.core.reset()
            return True, "filter re-initialises on the next VO estimate"
        if cmd.verb == "counts":
            return True, json.dumps(self.core.status(self.clock.now_ns()).counts, sort_keys=True)
        return None


def main(argv: list[str]) -> int:
    return run_node(FusionNode, argv)
