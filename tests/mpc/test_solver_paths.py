"""The condensed per-axis path (DAQP, the default) and the reference path (the full sparse
QP on OSQP) give the same controller: the same u_0 to 1e-4 and the same mode on every step
of both reference flights (spiral, hourglass), RAMPC and SAMPC; and one condensed QP
equals the full QP (cost and inputs) against cvxpy."""
from __future__ import annotations

from itertools import pairwise

import msgspec
import numpy as np
import pytest

from services.mpc.axis_qp import axis_of
from services.mpc.condensed import CondensedModes
from services.mpc.controller import ContractController
from services.mpc.discretisation import DelayModel
from services.mpc.reference import hourglass, spiral
from tests.mpc.flights import exact_reference, fly_closed_loop, replay
from tests.mpc.test_qp_cvxpy import cvxpy_qp

STEPS = 340   # 17 s of flight at 20 Hz: the whole spiral, the hourglass and its hold


def backend(config, name: str):
    return msgspec.structs.replace(config, solver=msgspec.structs.replace(config.solver,
                                                                          backend=name))


def test_the_reference_flights_below_fly_deploy_mpc_tomls_tracking_terminal_set(robust, stochastic):
    """So the equivalence below covers the default terminal set (services/mpc/tracking_set.py):
    (x_{N+1}, u_N, p_s) per axis, one more variable per QP."""
    for design in (robust, stochastic):
        assert all(t.H.shape[1] == 4 for ps in design.pairs.values() for t in ps.terminal)


@pytest.mark.parametrize(("kind", "alpha"), [("rampc", 0.0), ("rampc", 0.01), ("sampc", 0.01)])
@pytest.mark.parametrize("make_traj", [spiral, hourglass], ids=["spiral", "hourglass"])
def test_daqp_path_equals_exact_osqp_on_every_step(profile, config, robust, stochastic,
                                                   kind, alpha, make_traj):
    """alpha = 0 (deploy/mpc.toml) stays in mode 3 on most steps; alpha = 0.01 per W makes
    the power term switch modes along both flights."""
    cfg = msgspec.structs.replace(config, controller=kind, cost=msgspec.structs.replace(
        config.cost, alpha=alpha))
    design = robust if kind == "rampc" else stochastic
    traj = make_traj()
    flight = exact_reference(cfg, profile, design, traj, STEPS)
    daqp = ContractController(backend(cfg, "daqp"), profile, trajectory=traj, design=design)
    assert daqp.selector.condensed is not None and not daqp.selector.qps
    du, same, n = replay(daqp, flight)
    assert du <= 1e-4
    assert same == n == STEPS
    switches = sum(a.next_mode != b.next_mode for a, b in pairwise(flight))
    assert switches > 0 or alpha == 0.0


def test_deploy_osqp_settings_choose_the_same_modes_as_daqp(profile, config, robust):
    """At its deploy tolerance (eps 1e-4) OSQP's u_0 is within its own tolerance scale of
    DAQP's and the closed loops choose the same mode on every step."""
    traj = spiral()
    osqp = ContractController(backend(config, "osqp"), profile, trajectory=traj, design=robust)
    flight = fly_closed_loop(osqp, traj, STEPS)
    du, same, n = replay(ContractController(backend(config, "daqp"), profile, trajectory=traj,
                                            design=robust), flight)
    assert same == n
    assert du <= 2e-3


@pytest.mark.parametrize("pair", [(3, 3), (0, 3), (2, 1)])
def test_condensed_qp_equals_cvxpy(robust, config, pair: tuple[int, int]):
    i, j = pair
    condensed = CondensedModes(robust, backend(config, "daqp"), [j])
    ref = spiral().horizon(2.0, robust.horizon, robust.period_s)
    x_hat = np.array([1.0, 0.5, -1.2, -0.4, 0.6, 0.1])
    u_prev = np.array([0.05, -0.1, 0.3])
    (res,) = condensed.solve(i, x_hat, u_prev, ref)
    value, u = cvxpy_qp(robust, i, j, config, x_hat, u_prev, ref)
    assert res.ok
    assert res.cost == pytest.approx(value, rel=1e-6, abs=1e-7)
    np.testing.assert_allclose(res.u, u, atol=1e-4)   # CLARABEL's own accuracy
    # the states it reports follow eq. (2) from x_hat under those inputs
    mi, mj = robust.modes[i].model, robust.modes[j].model
    x1 = mi.a @ x_hat + mi.b1 @ u_prev + mi.b2 @ res.u[0]
    np.testing.assert_allclose(res.x[0], x1, atol=1e-12)
    np.testing.assert_allclose(res.x[1], mj.a @ x1 + mj.b1 @ res.u[0] + mj.b2 @ res.u[1],
                               atol=1e-12)


def test_a_model_that_couples_axes_is_refused(robust):
    m = robust.modes[0].model
    a = m.a.copy()
    a[0, 4] = 1e-3   # north position driven by east velocity
    with pytest.raises(ValueError, match="couples axes"):
        axis_of(DelayModel(m.period_s, m.delta_s, a, m.b1, m.b2), 0)
