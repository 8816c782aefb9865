"""Candidate feedback gains K(delta) of eq. (14)-(15), one per axis and mode.

The report asks for K_j that stabilise the nominal system "as fast as possible so that the
sets Z_j shrink as little as possible" and remarks that a nilpotent K_j stops the
shrinking after M steps. A deadbeat gain is not the whole answer here: cancelling a
velocity kick fast costs input, and the input tightening is the l1-norm of the input
response. So the closed-loop poles (0, r1, r2) of the 3-state augmented axis model are
placed by Ackermann's formula and (r1, r2) chosen on a grid to maximise the smallest
remaining fraction of the p, v and u ranges after the tightening over the horizon and
the terminal tail (r1 = r2 = 0 is the nilpotent gain).

Ties are broken deliberately, not by grid order: when two gains leave the same fraction
(e.g. with no disturbance every stable gain scores 1.0), the one with the smaller
infinite-horizon LQ cost trace(P_K) under the MPC's own (Q, R) wins (lq_cost). The
classical (delay-unaware, disturbance-free) baseline has nothing to tighten, so it takes
the LQR gain of the discrete algebraic Riccati equation (lqr_gain) outright.
"""
from __future__ import annotations

import itertools

import numpy as np

from services.mpc.polytope import GeneratorSet
from services.mpc.sets import AxisModel


def ackermann(a: np.ndarray, b: np.ndarray, poles: tuple[float, ...]) -> np.ndarray:
    """K (n,) such that eig(A + b K) = poles (single input), Ackermann's formula."""
    n = a.shape[0]
    ctrb = np.column_stack([np.linalg.matrix_power(a, i) @ b for i in range(n)])
    coeffs = np.poly(poles)  # s^n + c1 s^{n-1} + ... + cn
    phi = sum(c * np.linalg.matrix_power(a, n - i) for i, c in enumerate(coeffs))
    e_last = np.zeros(n)
    e_last[-1] = 1.0
    return -e_last @ np.linalg.solve(ctrb, phi)


def closed_loop(am: AxisModel, k: np.ndarray) -> np.ndarray:
    """Phi = A_hat + B_hat K (the L_{j+1} = Phi L_j recursion of eq. 15)."""
    return am.a_hat + np.outer(am.b_hat, k)


def response_margins(phi: np.ndarray, f_hat: np.ndarray, w: GeneratorSet,
                     steps: int) -> np.ndarray:
    """(steps, 3): h_{L_l F W_hat}(e_i) for l = 0..steps-1, with L_l = Phi^l: the support
    of a generator set along e_i, sum_g |e_i' L_l F M_g| r_g, for all l and i at once."""
    n = phi.shape[0]
    if not w.gens:
        return np.zeros((steps, n))
    m = np.hstack([f_hat @ g.m for g in w.gens])       # F M_g side by side: (n, sum q_g)
    r = np.concatenate([g.r for g in w.gens])
    powers = np.empty((steps, n, n))
    powers[0] = np.eye(n)
    for step in range(1, steps):
        powers[step] = phi @ powers[step - 1]
    return np.abs(powers @ m) @ r


def gain_score(am: AxisModel, k: np.ndarray, w: GeneratorSet, half_widths: np.ndarray,
               e_r: np.ndarray, tail_steps: int,
               switches: tuple[GeneratorSet, ...] = ()) -> float:
    """Smallest remaining fraction of the (p, v, u) half-ranges after E, all of W_hat and
    the worst single mode-switch term of eq. (13b)."""
    phi = closed_loop(am, k)
    if np.max(np.abs(np.linalg.eigvals(phi))) >= 1.0:
        return -np.inf
    same = response_margins(phi, am.f_hat, w, tail_steps)
    total = same.sum(axis=0)
    for sw in switches:
        extra = response_margins(phi, am.f_hat, sw, tail_steps // 4) - same[: tail_steps // 4]
        total = np.maximum(total, same.sum(axis=0) + extra.max(axis=0))
    total[:2] += e_r
    return float(np.min((half_widths - total) / half_widths))


#: two gain scores closer than this are a tie (broken by lq_cost)
SCORE_TIE = 1e-9


def stage_weights(q_pv: tuple[float, float], r: float) -> tuple[np.ndarray, float]:
    """(Q~, R) of the augmented axis z = (p, v, u_prev): diag(q_p, q_v, 0) and r."""
    return np.diag([q_pv[0], q_pv[1], 0.0]), float(r)


def lqr_gain(am: AxisModel, q_t: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the DARE P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q~, u = K z (K = -(R + B'PB)^-1 B'PA)."""
    from scipy.linalg import solve_discrete_are
    a, b = am.a_hat, am.b_hat[:, None]
    p = solve_discrete_are(a, b, q_t, np.array([[r]]))
    k = -np.linalg.solve(np.array([[r]]) + b.T @ p @ b, b.T @ p @ a)[0]
    return k, p


def lq_cost(am: AxisModel, k: np.ndarray, q_t: np.ndarray, r: float) -> float:
    """trace(P_K), P_K = Phi' P_K Phi + Q~ + r K'K (the Lyapunov cost of u = K z); inf if unstable."""
    from scipy.linalg import solve_discrete_lyapunov
    phi = closed_loop(am, k)
    if np.max(np.abs(np.linalg.eigvals(phi))) >= 1.0:
        return np.inf
    return float(np.trace(solve_discrete_lyapunov(phi.T, q_t + r * np.outer(k, k))))


def choose_gain(am: AxisModel, w: GeneratorSet, half_widths: np.ndarray, e_r: np.ndarray,
                grid: list[float], tail_steps: int = 200,
                switches: tuple[GeneratorSet, ...] = (),
                weights: tuple[np.ndarray, float] | None = None) -> tuple[np.ndarray, float]:
    """Best (K, score) over poles (0, r1, r2), r1 <= r2 from the grid; ties (SCORE_TIE)
    go to the smaller lq_cost under ``weights`` = stage_weights(...) (else to the first)."""
    best_k, best_score, best_lq = None, -np.inf, np.inf
    for r1, r2 in itertools.combinations_with_replacement(sorted(grid), 2):
        k = ackermann(am.a_hat, am.b_hat, (0.0, r1, r2))
        score = gain_score(am, k, w, half_widths, e_r, tail_steps, switches)
        if not np.isfinite(score):
            continue
        lq = lq_cost(am, k, *weights) if weights is not None else 0.0
        if score > best_score + SCORE_TIE or (abs(score - best_score) <= SCORE_TIE and lq < best_lq):
            best_k, best_score, best_lq = k, score, lq
    if best_k is None:
        raise ValueError("choose_gain: the pole grid is empty or no gain is stable")
    return best_k, best_score
