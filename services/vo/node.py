"""VO node: CameraFrame + fcu attitude/range + Contract -> VoEstimate (the contract VO),
or GroundTruth + Contract -> VoEstimate (the truth-injected estimator, released at
exactly stamp + delta on the stack clock). The contract VO's estimates are judged in
flight by the contract monitor (delivered delay, innovation against the fused state);
a mode that breaks its contract is published on vo/violation (ContractViolation)."""
from __future__ import annotations

import math
from typing import Literal

import msgspec
import numpy as np

from schemas.image import frame_to_image
from schemas.messages import (
    AttitudeSample,
    CameraFrame,
    CameraInfo,
    Contract,
    ContractViolation,
    GroundTruth,
    RangeSample,
    StateEstimate,
    VoEstimate,
)
from schemas.profile import load_profile
from services.runtime.node import Node, run_node
from services.vo.contract_monitor import ContractMonitor, MonitorConfig
from services.vo.contract_vo import ContractVo, VoFrame
from services.vo.deadline import ModelComputeClock, WallComputeClock
from services.vo.injected import InjectedConfig, InjectedEstimator
from services.vo.vo_config import VoConfig, modes_from_profile


class VoNodeConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """estimator: "vo" (visual odometry) or "injected" (truth + profiled delay/error).
    profile: contract profile TOML (modes: knobs, delta, sigma). initial_mode: first mode.
    frame_topic / info_topic: where frames and their CameraInfo come from.
    seed: RNG seed of the injected errors. initial_position_ned_m: VO start [m].
    compute_clock: the VO's compute time: "wall" (measured) or "model" (vo.cost_model:
    deterministic, for a lockstep run that must repeat bit for bit).
    monitor: the online contract monitor (services/vo/contract_monitor.py)."""

    estimator: Literal["vo", "injected"] = "vo"
    profile: str = "deploy/profiles/sim-vo.toml"
    initial_mode: int = 0
    frame_topic: str = "camera/frame"
    info_topic: str = "camera/info"
    seed: int = 0
    initial_position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    compute_clock: Literal["wall", "model"] = "wall"
    vo: VoConfig = msgspec.field(default_factory=VoConfig)
    injected: InjectedConfig = msgspec.field(default_factory=InjectedConfig)
    monitor: MonitorConfig = msgspec.field(default_factory=MonitorConfig)


class VoNode(Node):
    """Contract visual odometry / truth-injected contract estimator."""

    service = "vo"
    config_type = VoNodeConfig

    def setup(self) -> None:
        c = self.config
        self.profile = load_profile(c.profile)
        self.pub = self.publisher(VoEstimate)
        self.subscribe(Contract, self.on_contract)
        self.vo: ContractVo | None = None
        self.injected: InjectedEstimator | None = None
        self._early_contract: Contract | None = None
        if c.estimator == "injected":
            self.injected = InjectedEstimator(self.profile, np.random.default_rng(c.seed), c.injected, c.initial_mode)
            self.subscribe(GroundTruth, self.on_truth)
            return
        if self.lockstep and c.compute_clock == "wall":
            self.log.warning("wall compute clock in lockstep: the VO's deadlines depend on the machine's "
                             "load and a run does not repeat (compute_clock = \"model\" repeats)")
        self.attitude: AttitudeSample | None = None
        self.range_m = math.nan
        self.monitor = ContractMonitor(self.profile, c.monitor)
        self.pub_violation = self.publisher(ContractViolation)
        self.reference: StateEstimate | None = None
        self.subscribe(StateEstimate, self.on_reference, latest=True)
        self.subscribe(c.info_topic, self.on_info, latest=True)
        self.subscribe(AttitudeSample, self.on_attitude, latest=True)
        self.subscribe(RangeSample, self.on_range, latest=True)
        self.subscribe(c.frame_topic, self.on_frame, latest=True)

    def on_contract(self, msg: Contract) -> None:
        target = self.injected or self.vo
        if target is None:  # VO not built yet (no CameraInfo): applied when it is
            self._early_contract = msg
            return
        try:
            target.request_mode(msg.mode_id, msg.from_frame_seq)
        except KeyError as e:
            self.health.error(str(e))

    def on_info(self, info: CameraInfo) -> None:
        if self.vo is None:
            c = self.config
            clock = ModelComputeClock(c.vo.cost_model) if c.compute_clock == "model" else WallComputeClock()
            self.vo = ContractVo(info, modes_from_profile(self.profile), c.vo, c.initial_mode,
                                 c.initial_position_ned_m, clock)
            if self._early_contract is not None:
                self.on_contract(self._early_contract)

    def on_reference(self, msg: StateEstimate) -> None:
        if msg.kind == "frame":
            self.reference = msg

    def on_attitude(self, msg: AttitudeSample) -> None:
        self.attitude = msg

    def on_range(self, msg: RangeSample) -> None:
        self.range_m = msg.distance_m

    def on_frame(self, frame: CameraFrame) -> None:
        if self.vo is None or self.attitude is None:
            self.ratelog.warning("wait", "frame dropped: no CameraInfo or attitude yet")
            return
        arrival = self.vo.clock.now_s()
        image = frame_to_image(frame)
        est = self.vo.process(VoFrame(image=image, stamp_ns=frame.stamp_ns, frame_seq=frame.seq,
                                      q_wxyz=self.attitude.q_wxyz, range_m=self.range_m, arrival_s=arrival))
        self.pub.put(est)
        self.health.flag("deadline_missed", not est.deadline_met)
        self._monitor(est, self.vo.clock.now_s() - arrival - est.compute_time_s)

    def _monitor(self, est: VoEstimate, publish_delay_s: float) -> None:
        """Judge the estimate against its contract; publish what the monitor decides."""
        verdicts = self.monitor.tick(est.stamp_ns)
        violation = self.monitor.on_estimate(est, max(publish_delay_s, 0.0), self.reference)
        for v in [*verdicts, *([violation] if violation is not None else [])]:
            self.pub_violation.put(v)
        self.health.flag("contract_violated", bool(self.monitor.blocked))

    def on_truth(self, truth: GroundTruth) -> None:
        assert self.injected is not None  # subscribed only for the injected estimator
        est = self.injected.on_truth(truth)
        if est is not None:  # its own release time: the queue head may be older (delta > T)
            self.at(est.stamp_ns + int(round(est.deadline_s * 1e9)), self.release)

    def release(self, now_ns: int) -> None:
        assert self.injected is not None
        for est in self.injected.due(now_ns):
            self.pub.put(est)


def main(argv: list[str]) -> int:
    return run_node(VoNode, argv)
