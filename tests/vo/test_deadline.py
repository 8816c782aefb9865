"""The anytime contract's clock (services/vo/deadline.py) with a cost model: exact figures."""
from __future__ import annotations

import pytest

from services.vo.deadline import (
    Charge,
    CostModel,
    FrameBudget,
    ModelComputeClock,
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
