"""The anytime contract's clock (services/vo/deadline.py) with a cost model: exact figures."""
from __future__ import annotations

import numpy as np
import pytest

from services.vo.deadline import (
    Charge,
    CostModel,
    FrameBudget,
    ModelComputeClock,
    OverrunMargin,
    StageCost,
    StageCostModel,
    WallComputeClock,
)


def test_the_model_clock_advances_only_by_charged_work():
    model = CostModel(klt=StageCostModel(fixed_s=1e-3, per_unit_s=1e-5), refine=StageCostModel(per_unit_s=2e-4))
    trace: list[Charge] = []
    clock = ModelComputeClock(model, trace)
    assert clock.now_s() == clock.now_s() == 0.0
    clock.charge("klt", 100)
    clock.charge("refine", 3)
    assert clock.now_s() == pytest.approx(1e-3 + 100 * 1e-5 + 3 * 2e-4, abs=1e-15)
    assert clock.cpu_s() == clock.now_s()
    assert [(c.stage, c.units) for c in trace] == [("klt", 100), ("refine", 3)]
    assert trace[1].t_s == pytest.approx(2e-3) and clock.charged == {"klt": 100, "refine": 3}


def test_a_budget_on_the_model_clock_fits_exactly_what_is_left():
    clock = ModelComputeClock(CostModel(frame=StageCostModel(fixed_s=4e-4)))
    clock.charge("frame", 1)
    budget = FrameBudget(2e-3, margin_s=1e-4, clock=clock)
    clock.charge("frame", 1)
    assert budget.elapsed_s() == pytest.approx(4e-4)
    assert budget.remaining_s() == pytest.approx(2e-3 - 1e-4 - 4e-4)
    assert budget.fits(1.4e-3) and not budget.fits(1.6e-3)


def test_learnt_stage_cost_converges_to_the_measured_cost_and_budgets_by_it():
    cost = StageCost.from_model(StageCostModel(fixed_s=1e-4, per_unit_s=1e-6))
    for _ in range(200):
        cost.update(1e-4 + 50 * 4e-6, 50)
    assert cost.per_unit_s == pytest.approx(4e-6, rel=1e-2)
    assert cost.fixed_s == pytest.approx(1e-4, rel=1e-2)
    assert cost.affordable_units(1e-4 + 9 * 4.1e-6) == 9
    exact = StageCost.from_model(StageCostModel(fixed_s=1e-4, per_unit_s=4e-6))
    assert exact.affordable_units(1e-4 + 10 * 4e-6 + 1e-9) == 10
    assert exact.affordable_units(5e-5) == 0
    assert StageCost(0.0).affordable_units(0.0) == 1 << 30


def test_the_online_fit_finds_both_the_fixed_and_the_per_unit_cost_as_the_map_shrinks():
    """A wrong fixed part in the prior (2e-4 against a true 5e-4) must not inflate the
    per-unit cost when the unit count changes: both parts are fitted."""
    cost = StageCost.from_model(StageCostModel(fixed_s=2e-4, per_unit_s=2e-6))
    for k in range(300):
        units = 100 - (k % 90)  # a map decaying from 100 to 11 points, again and again
        cost.update(5e-4 + 3e-6 * units, units)
    assert cost.fixed_s == pytest.approx(5e-4, rel=1e-3)
    assert cost.per_unit_s == pytest.approx(3e-6, rel=1e-3)


def test_the_wall_clock_ignores_charges_and_moves_by_itself():
    clock = WallComputeClock()
    t0 = clock.now_s()
    clock.charge("detect", 1e9)  # a charge is not time: the work itself is
    assert clock.now_s() >= t0 and not vars(clock)


def test_the_overrun_margin_settles_where_the_share_of_late_frames_is_its_target():
    """Work past the last budget check (exponential, mean 0.2 ms): the learnt margin ends
    near that tail's 99th percentile (0.2 ms x ln 100 = 0.92 ms), and 1 % of frames are late."""
    margin = OverrunMargin(floor_s=1e-4, ceiling_s=3e-3, step_s=5e-5, late_share=0.01)
    overrun = np.random.default_rng(0).exponential(2e-4, 40000)
    late = []
    for o in overrun:
        late.append(bool(o > margin.margin_s))
        margin.update(late[-1])
    assert np.mean(late[10000:]) == pytest.approx(0.01, abs=0.003)
    assert margin.margin_s == pytest.approx(2e-4 * np.log(100), rel=0.35)


def test_the_overrun_margin_stays_between_its_floor_and_its_ceiling():
    margin = OverrunMargin(floor_s=3e-4, ceiling_s=1e-3, step_s=2e-4, late_share=0.01)
    for _ in range(20):
        margin.update(True)
    assert margin.margin_s == 1e-3
    for _ in range(20000):
        margin.update(False)
    assert margin.margin_s == 3e-4
