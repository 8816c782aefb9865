"""The real contract VO in a lockstep flight: each rendered frame of the sim's downward
camera goes through ContractVo under the contracted mode, with the autopilot attitude
(the sim's true q, as the injected path uses) and the range finder at the frame instant.

Release (DESIGN.md §1): the estimate of frame k leaves the VO at
t_s,k + max(delta_k, compute_k), compute_k the wall time ContractVo measured for it
(time.perf_counter, frame arrival to estimate). A compute time beyond delta_k is a
contract violation: the MPC's setpoint then reaches the sim after its apply_at and is
applied late, at once (counted by the sim). The sim's clock stands still while the VO
computes, so only this release rule turns compute time into simulated time.

Same interface as services/vo/injected.py's InjectedEstimator as the flight uses it:
``request_mode``, ``frame_seq``, ``due(now_ns)``, ``next_release_ns()``.
"""
from __future__ import annotations

import math
import time

import msgspec
import numpy as np

from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST, CameraFrame, VoEstimate
from schemas.profile import ContractProfile
from services.sim.simulator import Simulator
from services.vo.contract_vo import ContractVo, VoFrame
from services.vo.release_queue import ReleaseQueue
from services.vo.vo_config import VoConfig, modes_from_profile


class VoFrameRecord(msgspec.Struct, kw_only=True):
    """What happened to one frame: stamp [ns], the mode it ran under, compute time [s],
    the contract's delta [s], quality (0 ok, 1 degraded, 2 lost), features used."""

    stamp_ns: int
    mode_id: int
    compute_s: float
    delta_s: float
    quality: int
    n_features: int

    @property
    def missed(self) -> bool:
        return self.compute_s > self.delta_s


class LockstepVo:
    """ContractVo fed from a Simulator at the frame instants t_s,k = k T (see module doc)."""

    def __init__(self, sim: Simulator, profile: ContractProfile, config: VoConfig | None = None,
                 initial_mode: int | None = None, initial_position_ned_m=(0.0, 0.0, 0.0)) -> None:
        info = sim.camera_info()
        if info is None:
            raise ValueError("LockstepVo needs the sim's camera (SimOptions.camera_enabled)")
        self.sim = sim
        self.period_ns = int(round(profile.frame_period_s * 1e9))
        self.vo = ContractVo(info, modes_from_profile(profile), config, initial_mode, initial_position_ned_m)
        self.frame_seq = 0  # seq of the next frame (a Contract's from_frame_seq)
        self.records: list[VoFrameRecord] = []
        self.misaligned = 0  # frames whose stamp is not a multiple of T
        self.missing = 0  # frame instants at which the sim rendered no frame
        self._releases = ReleaseQueue()

    @property
    def mode_id(self) -> int:
        return self.vo.mode.mode_id

    def request_mode(self, mode_id: int, from_frame_seq: int = 0) -> None:
        self.vo.request_mode(mode_id, from_frame_seq)

    def discard_frames(self) -> None:
        """Drop frames rendered so far (before the flight's first frame instant)."""
        for f in self.sim.drain_frames():
            self.frame_seq = f.seq + 1

    def on_frame_instant(self, t_s_ns: int, q_wxyz) -> VoEstimate | None:
        """Process the frame exposed at t_s_ns (the sim stepped exactly there) with the
        autopilot attitude q_wxyz; queue its estimate for release at t_s + max(delta,
        compute). None (counted) if the sim rendered no frame at t_s_ns."""
        frames = self.sim.drain_frames()
        self.misaligned += sum(f.stamp_ns % self.period_ns != 0 for f in frames)
        frame = next((f for f in frames if f.stamp_ns == t_s_ns), None)
        if frame is None:
            self.missing += 1
            return None
        est = self.vo.process(self._vo_frame(frame, q_wxyz))
        self.frame_seq = frame.seq + 1
        self.records.append(VoFrameRecord(stamp_ns=est.stamp_ns, mode_id=est.mode_id, compute_s=est.compute_time_s,
                                          delta_s=est.deadline_s, quality=est.quality, n_features=est.n_features))
        delta_ns = int(round(est.deadline_s * 1e9))  # as the flight rounds apply_at
        release = t_s_ns + max(delta_ns, int(math.ceil(est.compute_time_s * 1e9)))
        self._releases.push(release, est)
        return est

    def _vo_frame(self, frame: CameraFrame, q_wxyz) -> VoFrame:
        """The VO's input: the image, the attitude and the newest range reading (NaN if none)."""
        image = np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.step)[:, :frame.width]
        rng = self.sim.range()
        range_m = rng.distance_m if rng is not None and rng.stamp_ns <= frame.stamp_ns else math.nan
        q = tuple(float(v) for v in q_wxyz)
        return VoFrame(image=image, stamp_ns=frame.stamp_ns, frame_seq=frame.seq, q_wxyz=q,
                       range_m=range_m, arrival_s=time.perf_counter())

    def due(self, now_ns: int) -> list[VoEstimate]:
        """Estimates whose release time has passed, oldest first."""
        return self._releases.due(now_ns)

    def next_release_ns(self) -> int | None:
        return self._releases.next_release_ns()


def quality_counts(records: list[VoFrameRecord]) -> dict[str, int]:
    """Frames per VO outcome: degraded, lost, deadline missed (compute > delta)."""
    return {"degraded": sum(r.quality == QUALITY_DEGRADED for r in records),
            "lost": sum(r.quality == QUALITY_LOST for r in records),
            "deadline_missed": sum(r.missed for r in records)}
