"""The OSQP problem equals an independent cvxpy formulation of eq. (12) to solver tolerance."""
from __future__ import annotations

import cvxpy as cp
import msgspec
import numpy as np
import pytest

from services.mpc.model import AXIS_INPUT
from services.mpc.qp import ModeQP, cost_matrices
from services.mpc.reference import spiral


def cvxpy_qp(design, i, j, config, x_hat, u_prev, ref):
    n = design.horizon
    mi, mj = design.modes[i].model, design.modes[j].model
    q_mat, r_mat = cost_matrices(config)
    x = cp.Variable((n + 2, 6))
    u = cp.Variable((n + 1, 3))
    sets = design.pairs[(i, j)]
    cons = [x[0] == x_hat, x[1] == mi.a @ x_hat + mi.b1 @ u_prev + mi.b2 @ u[0]]
    for k in range(1, n + 1):
        cons.append(x[k + 1] == mj.a @ x[k] + mj.b1 @ u[k - 1] + mj.b2 @ u[k])
        for axis in range(3):
            z = cp.hstack([x[k, axis], x[k, 3 + axis], u[k - 1, AXIS_INPUT[axis]]])
            cons += [z >= sets.lo[k, axis], z <= sets.hi[k, axis]]
    p_s = cp.Variable(3)      # the tracking set's artificial steady state (unused otherwise)
    tracking = sets.terminal[0].H.shape[1] == 4
    for axis, zf in enumerate(sets.terminal):
        z = cp.hstack([x[n + 1, axis], x[n + 1, 3 + axis], u[n, AXIS_INPUT[axis]]]
                      + ([p_s[axis]] if tracking else []))
        cons.append(zf.H @ z <= zf.h)
    cost = sum(cp.quad_form(x[k] - ref[k], q_mat) for k in range(n + 1))
    cost += sum(cp.quad_form(u[k], r_mat) for k in range(n + 1))
    if tracking:
        cost += config.tracking.offset_weight_per_m2 * cp.sum_squares(p_s - ref[n, :3])
    for axis, p3 in enumerate(design.modes[j].terminal_cost):   # the classical baseline's DARE P
        r_next = (ref[n, axis] + design.period_s * ref[n, 3 + axis], ref[n, 3 + axis])   # r_{N+1}
        z = cp.hstack([x[n + 1, axis] - r_next[0], x[n + 1, 3 + axis] - r_next[1], u[n, AXIS_INPUT[axis]]])
        cost += cp.quad_form(z, 0.5 * (p3 + p3.T))
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL)
    return prob.value, u.value


@pytest.mark.parametrize("terminal", ["robust", "invariant"], ids=["tracking", "invariant"])
@pytest.mark.parametrize("pair", [(3, 3), (0, 3), (2, 1)])
def test_osqp_solution_equals_cvxpy(request, config, pair: tuple[int, int], terminal: str):
    """robust: deploy/mpc.toml's design (the tracking set); invariant: Z_f (eq. 16-17)."""
    robust = request.getfixturevalue(terminal)
    i, j = pair
    tight = msgspec.structs.replace(config, solver=msgspec.structs.replace(
        config.solver, eps_abs=1e-8, eps_rel=1e-8, polish=True, max_iter=20000))
    qp = ModeQP(robust, i, j, tight)
    ref = spiral().horizon(2.0, robust.horizon, robust.period_s)
    x_hat = np.array([1.0, 0.5, -1.2, -0.4, 0.6, 0.1])
    u_prev = np.array([0.05, -0.1, 0.3])
    res = qp.solve(x_hat, u_prev, ref)
    value, u = cvxpy_qp(robust, i, j, tight, x_hat, u_prev, ref)
    assert res.ok
    assert res.cost == pytest.approx(value, rel=1e-5, abs=1e-6)
    np.testing.assert_allclose(res.u, u, atol=1e-4)


def test_default_solver_settings_stay_close_to_cvxpy(robust, config):
    qp = ModeQP(robust, 1, 1, config)
    ref = spiral().horizon(5.0, robust.horizon, robust.period_s)
    x_hat = np.array([0.3, -0.2, -1.0, 0.2, 0.0, 0.0])
    res = qp.solve(x_hat, np.zeros(3), ref)
    value, u = cvxpy_qp(robust, 1, 1, config, x_hat, np.zeros(3), ref)
    assert res.cost == pytest.approx(value, rel=1e-2)
    np.testing.assert_allclose(res.u[0], u[0], atol=5e-3)


def test_direct_extension_calls_give_the_public_api_result(robust, config):
    """ModeQP's fast path (the OSQP extension object) and its public-API fallback agree."""
    fast, public = ModeQP(robust, 2, 3, config), ModeQP(robust, 2, 3, config)
    public._ext = None
    ref = spiral().horizon(3.0, robust.horizon, robust.period_s)
    x_hat = np.array([0.4, 0.1, -1.1, 0.3, -0.2, 0.0])
    for u_prev in (np.zeros(3), np.array([0.02, -0.05, 0.4])):
        a, b = fast.solve(x_hat, u_prev, ref), public.solve(x_hat, u_prev, ref)
        assert a.ok and b.ok
        assert a.cost == pytest.approx(b.cost, rel=1e-12)
        np.testing.assert_allclose(a.u, b.u, atol=1e-12)


@pytest.fixture(scope="module")
def classical(profile, config):
    from services.mpc.controller import load_design
    return load_design(profile, config, "classical")


@pytest.mark.parametrize("backend", ["osqp", "daqp"])
def test_classical_qp_with_its_dare_terminal_cost_equals_cvxpy(classical, config, backend):
    """The classical baseline's horizon ends on (z_{N+1} - z_r)' P z_{N+1} - z_r), P the DARE solution
    of its own (Q, R): the full OSQP QP and the condensed DAQP QP against cvxpy."""
    from services.mpc.condensed import CondensedModes
    assert all(len(md.terminal_cost) == 3 for md in classical.modes)
    tight = msgspec.structs.replace(config, solver=msgspec.structs.replace(
        config.solver, backend=backend, eps_abs=1e-8, eps_rel=1e-8, polish=True, max_iter=20000))
    ref = spiral().horizon(2.0, classical.horizon, classical.period_s)
    x_hat = np.array([1.0, 0.5, -1.2, -0.4, 0.6, 0.1])
    u_prev = np.array([0.05, -0.1, 0.3])
    res = (ModeQP(classical, 3, 3, tight).solve(x_hat, u_prev, ref) if backend == "osqp"
           else CondensedModes(classical, tight, [3]).solve(3, x_hat, u_prev, ref)[0])
    value, u = cvxpy_qp(classical, 3, 3, tight, x_hat, u_prev, ref)
    assert res.ok
    assert res.cost == pytest.approx(value, rel=1e-5, abs=1e-6)
    np.testing.assert_allclose(res.u, u, atol=1e-4)
