"""The anytime contract's clock: how much of the deadline delta is left for a frame.

Compute time is measured with ``time.perf_counter`` from the frame's arrival (the
quantity the profiler records, report Sec. VII-A); stage costs are learnt as
exponential moving averages so a stage is skipped or shrunk when it would not fit.
"""
from __future__ import annotations

import time


class FrameBudget:
    """Deadline of one frame. ``start_s``: perf_counter at frame arrival; deadline_s [s]."""

    __slots__ = ("start_s", "deadline_s", "margin_s")

    def __init__(self, deadline_s: float, start_s: float | None = None, margin_s: float = 0.0) -> None:
        self.start_s = time.perf_counter() if start_s is None else start_s
        self.deadline_s = deadline_s
        self.margin_s = margin_s

    def elapsed_s(self) -> float:
        return time.perf_counter() - self.start_s

    def remaining_s(self) -> float:
        """Time left before the deadline minus the safety margin [s] (may be negative)."""
        return self.deadline_s - self.margin_s - self.elapsed_s()

    def fits(self, cost_s: float) -> bool:
        return cost_s <= self.remaining_s()


class StageCost:
    """EMA of a stage's cost per unit of work (per point, per cell, per iteration) [s]."""

    __slots__ = ("per_unit_s", "alpha", "fixed_s")

    def __init__(self, initial_per_unit_s: float, fixed_s: float = 0.0, alpha: float = 0.1) -> None:
        self.per_unit_s = initial_per_unit_s
        self.fixed_s = fixed_s
        self.alpha = alpha

    def predict(self, units: float) -> float:
        return self.fixed_s + self.per_unit_s * units

    def update(self, measured_s: float, units: float) -> None:
        if units > 0:
            sample = max(measured_s - self.fixed_s, 0.0) / units
            self.per_unit_s += self.alpha * (sample - self.per_unit_s)

    def affordable_units(self, budget_s: float) -> int:
        """Units that fit in budget_s (0 if none)."""
        if self.per_unit_s <= 0:
            return 1 << 30
        return max(int((budget_s - self.fixed_s) / self.per_unit_s), 0)
