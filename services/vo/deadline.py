"""The anytime contract's clock: how much of the deadline delta is left for a frame.

The VO reads compute time from a ComputeClock it is given:

- WallComputeClock: ``time.perf_counter`` from the frame's arrival (the quantity the
  profiler records, report Sec. VII-A); charging work is a no-op, the work takes the time;
- ThreadCpuComputeClock: the thread's CPU time (profiling on a shared machine: the
  compute an idle core would spend);
- ModelComputeClock: deterministic compute time that advances only when the VO charges
  work, by a CostModel (per stage: fixed_s + per_unit_s * units). Tests assert the
  anytime mechanism exactly with it, and a lockstep run stays bit-identical.

Stage costs are learnt online per mode (StageCost: a forgetting least-squares fit of the
fixed and per-unit parts, its prior the CostModel) so a stage is skipped or shrunk when it
would not fit.
"""
from __future__ import annotations

import time
from typing import Literal, NamedTuple, Protocol

import msgspec

Stage = Literal["frame", "klt", "ransac", "refine", "detect"]


class StageCostModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Cost of one stage run: fixed_s + per_unit_s * units [s]."""

    fixed_s: float = 0.0
    per_unit_s: float = 0.0

    def cost_s(self, units: float) -> float:
        return self.fixed_s + self.per_unit_s * units


class CostModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Compute cost of the VO's stages [s]; the prior of the learnt StageCosts, and what a
    ModelComputeClock charges. frame: per frame (frame check, geometry, message; 1 unit);
    klt: per tracked point; ransac: per point; refine: per Gauss-Newton iteration;
    detect: per detection grid cell."""

    frame: StageCostModel = StageCostModel(fixed_s=3e-4)
    klt: StageCostModel = StageCostModel(fixed_s=2e-4, per_unit_s=2e-6)
    ransac: StageCostModel = StageCostModel(fixed_s=1e-4, per_unit_s=2e-6)
    refine: StageCostModel = StageCostModel(per_unit_s=6e-5)
    detect: StageCostModel = StageCostModel(per_unit_s=4e-4)

    def stage(self, stage: Stage) -> StageCostModel:
        return {"frame": self.frame, "klt": self.klt, "ransac": self.ransac,
                "refine": self.refine, "detect": self.detect}[stage]


class ComputeClock(Protocol):
    """now_s(): compute clock [s]; cpu_s(): CPU time spent [s]; charge(stage, units): the
    VO ran (or is about to run) ``units`` of a stage's work."""

    def now_s(self) -> float: ...

    def cpu_s(self) -> float: ...

    def charge(self, stage: Stage, units: float) -> None: ...


class WallComputeClock:
    """Measured compute time: time.perf_counter, thread CPU time; charge is a no-op."""

    def now_s(self) -> float:
        return time.perf_counter()

    def cpu_s(self) -> float:
        return time.thread_time()

    def charge(self, stage: Stage, units: float) -> None:
        return None


class ThreadCpuComputeClock(WallComputeClock):
    """Measured compute time as the thread's CPU time (time.thread_time): what the work
    takes on a core of its own, whatever else the machine runs (a loaded machine stretches
    wall time by waiting, not by work; cache and SMT effects remain). charge: a no-op."""

    def now_s(self) -> float:
        return time.thread_time()


class Charge(NamedTuple):
    """One charge of a ModelComputeClock: stage, units, clock before it [s]."""

    stage: Stage
    units: float
    t_s: float


class ModelComputeClock:
    """Modelled compute time: starts at 0, advances by model.stage(s).cost_s(units) per
    charge and at no other time; the CPU time is the same figure (one core, no waiting).
    trace: a list that gets every Charge (None: not kept)."""

    def __init__(self, model: CostModel, trace: list[Charge] | None = None) -> None:
        self.model = model
        self.t_s = 0.0
        self.charged: dict[str, float] = {}
        self.trace = trace

    def now_s(self) -> float:
        return self.t_s

    def cpu_s(self) -> float:
        return self.t_s

    def charge(self, stage: Stage, units: float) -> None:
        if self.trace is not None:
            self.trace.append(Charge(stage, units, self.t_s))
        self.t_s += self.model.stage(stage).cost_s(units)
        self.charged[stage] = self.charged.get(stage, 0.0) + units


class FrameBudget:
    """Deadline of one frame. start_s: clock time at frame arrival (None: now); deadline_s,
    margin_s [s]; clock: the ComputeClock (default: the wall clock)."""

    __slots__ = ("start_s", "deadline_s", "margin_s", "clock")

    def __init__(self, deadline_s: float, start_s: float | None = None, margin_s: float = 0.0,
                 clock: ComputeClock | None = None) -> None:
        self.clock = clock or WallComputeClock()
        self.start_s = self.clock.now_s() if start_s is None else start_s
        self.deadline_s = deadline_s
        self.margin_s = margin_s

    def elapsed_s(self) -> float:
        return self.clock.now_s() - self.start_s

    def remaining_s(self) -> float:
        """Time left before the deadline minus the safety margin [s] (may be negative)."""
        return self.deadline_s - self.margin_s - self.elapsed_s()

    def fits(self, cost_s: float) -> bool:
        return cost_s <= self.remaining_s()


class OverrunMargin:
    """The margin a mode keeps before its deadline, learnt online so that a share
    ``late_share`` of its frames finish after the deadline (the work after the last budget
    check, and the clock's own jitter, are not in any stage's cost). Robbins-Monro quantile
    tracking: m <- m + step_s (1[late] - late_share), kept in [floor_s, ceiling_s]; at the
    fixed point P(late) = late_share."""

    __slots__ = ("margin_s", "floor_s", "ceiling_s", "step_s", "late_share")

    def __init__(self, floor_s: float, ceiling_s: float, step_s: float, late_share: float) -> None:
        self.margin_s = floor_s
        self.floor_s, self.ceiling_s = floor_s, max(ceiling_s, floor_s)
        self.step_s, self.late_share = step_s, late_share

    def update(self, late: bool) -> None:
        """One frame's outcome: did it finish after its deadline?"""
        m = self.margin_s + self.step_s * ((1.0 if late else 0.0) - self.late_share)
        self.margin_s = min(max(m, self.floor_s), self.ceiling_s)


class StageCost:
    """Online fit of a stage's cost y = fixed_s + per_unit_s * units [s] (exponentially
    weighted least squares, forgetting factor 1 - alpha): both parts are re-fitted, so a
    wrong fixed part does not leak into the per-unit cost as the unit count changes.

    The prior (the CostModel's figures) enters as two pseudo-observations, at 0 and at
    ``prior_units`` units, that are forgotten like any sample, plus a ridge of weight
    ``ridge`` on the fixed part towards the prior's that keeps the 2x2 system solvable when
    every sample has the same unit count (then the fixed part stays at the prior's and the
    per-unit part is fitted)."""

    __slots__ = ("per_unit_s", "fixed_s", "alpha", "_prior", "_ridge", "_s")

    def __init__(self, initial_per_unit_s: float, fixed_s: float = 0.0, alpha: float = 0.1,
                 prior_units: float = 100.0, ridge: float = 1e-6) -> None:
        self.per_unit_s = initial_per_unit_s
        self.fixed_s = fixed_s
        self.alpha = alpha
        self._prior = (fixed_s, initial_per_unit_s)
        self._ridge = ridge
        self._s = [0.0] * 5  # weighted sums: w, w u, w u^2, w y, w u y
        for u in (0.0, prior_units):
            self._add(fixed_s + initial_per_unit_s * u, u)

    @classmethod
    def from_model(cls, model: StageCostModel, alpha: float = 0.1) -> StageCost:
        return cls(model.per_unit_s, model.fixed_s, alpha)

    def predict(self, units: float) -> float:
        return self.fixed_s + self.per_unit_s * units

    def _add(self, y: float, u: float) -> None:
        for k, v in enumerate((1.0, u, u * u, y, u * y)):
            self._s[k] += v

    def update(self, measured_s: float, units: float) -> None:
        """One measured run of ``units`` units that took measured_s [s]."""
        if units <= 0:
            return
        self._s = [v * (1.0 - self.alpha) for v in self._s]
        self._add(measured_s, units)
        w, su, suu, sy, suy = self._s
        a0 = self._prior[0]
        lam = self._ridge
        # normal equations of sum w (y - a - b u)^2 + lam (a - a0)^2
        m00, m01, m11 = w + lam, su, suu
        r0, r1 = sy + lam * a0, suy
        det = m00 * m11 - m01 * m01
        a, b = (r0 * m11 - m01 * r1) / det, (m00 * r1 - m01 * r0) / det
        if a < 0.0:  # a cost is never negative: refit the per-unit part through 0
            a, b = 0.0, r1 / max(m11, 1e-300)
        self.fixed_s, self.per_unit_s = a, max(b, 0.0)

    def affordable_units(self, budget_s: float) -> int:
        """Units that fit in budget_s (0 if none)."""
        if self.per_unit_s <= 0:
            return 1 << 30
        return max(int((budget_s - self.fixed_s) / self.per_unit_s), 0)
