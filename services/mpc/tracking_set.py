"""Terminal ingredients for tracking: an invariant set over the state and an artificial
steady state (Limon, Alvarado, Alamo and Camacho, "MPC for tracking piecewise constant
references for constrained linear systems", Automatica 2008; robust form with the report's
tube, Appendix X-A/B), per axis.

Per axis the hover equilibria of eq. (10) are z_s(p_s) = E p_s = (p_s, 0, 0): any position,
at rest, with the input (tilt or thrust_accel) zero. The terminal law regulates to the
artificial steady state the QP chooses, kappa(z, p_s) = K (z - E p_s), and p_s stays put,
so the augmented state xi = (z, p_s) moves as

    xi+ = M xi + [L_N F; 0] w_hat,   M = [[Phi, (I - Phi) E], [0, 1]],   Phi = A_hat + B_hat K

(z_s is an equilibrium of A_hat: A_hat E = E). C_t is the maximal robust positively
invariant set of that system inside Z_N x P_lambda, where P_lambda is the tightened position
range of Z_N, less the disturbance's reach under the terminal law, shrunk about its centre by
lambda < 1 (which makes the set finitely determined: Gilbert & Tan 1991). The terminal
constraint of pair (i, j) is, as in eq. (16),

    (x_{N+1}, u_N, p_s) in C_t - [L_N F; 0] W_hat(eps_i, eps_j)

with p_s a decision variable of the QP. Recursive feasibility (Theorem V.1, Appendix X-B)
holds by the same argument as for Z_f: the shifted plan plus the terminal law, with the
previous step's p_s, is feasible at the next step. Unlike Z_f around one hover point, the
set admits any hover point of the tightened volume, so it does not pull the plan to the room
centre; a small offset cost on (p_s - r_N) keeps the QP strictly convex (its weight does not
affect feasibility).
"""
from __future__ import annotations

import numpy as np

from services.mpc.invariant import robust_invariant
from services.mpc.polytope import GeneratorSet, HPolytope

#: xi = (p, v, u_prev, p_s): the artificial steady state's column
PS_COLUMN = 3


def tracking_dynamics(phi: np.ndarray) -> np.ndarray:
    """M (4x4) of the module doc for Phi (3x3)."""
    e = np.array([1.0, 0.0, 0.0])
    m = np.zeros((4, 4))
    m[:3, :3] = phi
    m[:3, 3] = (np.eye(3) - phi) @ e
    m[3, 3] = 1.0
    return m


def lift(l_n_f: np.ndarray) -> np.ndarray:
    """[L_N F; 0] (4x2): a disturbance of z moves p_s not at all."""
    return np.vstack([l_n_f, np.zeros((1, l_n_f.shape[1]))])


def position_reach(phi: np.ndarray, dist: GeneratorSet, tol: float = 1e-12,
                   max_terms: int = 5000) -> float:
    """sum_{i >= 0} h_{Phi^i D}(e_p): how far the disturbances d in D (in z) push the position
    away from a steady state under the terminal law, for ever (the minimal RPI set's extent)."""
    e_p = np.array([[1.0, 0.0, 0.0]])
    power, total = np.eye(phi.shape[0]), 0.0
    for _ in range(max_terms):
        total += float(dist.mapped(power).support(e_p)[0])
        power = phi @ power
        if np.abs(power).max() < tol:
            return total
    raise ValueError(f"the terminal law's closed loop does not settle in {max_terms} steps")


def steady_state_range(lo: np.ndarray, hi: np.ndarray, reach_m: float, fraction: float
                       ) -> tuple[float, float]:
    """P_lambda: the position range of Z_N less the disturbance reach at either end, shrunk
    about its centre by lambda (its limit rows are then strictly implied: finite determination)."""
    c, half = (lo[0] + hi[0]) / 2.0, (hi[0] - lo[0]) / 2.0 - reach_m
    if half <= 0.0:
        raise ValueError(f"no steady state: the disturbance reach {reach_m:.3f} m exceeds the "
                         f"position range's half-width {(hi[0] - lo[0]) / 2.0:.3f} m")
    return c - fraction * half, c + fraction * half


def tracking_invariant(phi: np.ndarray, l_n_f: np.ndarray, w_hat: GeneratorSet, lo: np.ndarray,
                       hi: np.ndarray, fraction: float) -> HPolytope:
    """C_t over (p, v, u_prev, p_s): maximal RPI set of xi+ = M xi + [L_N F; 0] w_hat inside
    Z_N (lo, hi over (p, v, u)) x P_lambda."""
    ps_lo, ps_hi = steady_state_range(lo, hi, position_reach(phi, w_hat.mapped(l_n_f)), fraction)
    return robust_invariant(tracking_dynamics(phi), w_hat.mapped(lift(l_n_f)),
                            np.r_[lo, ps_lo], np.r_[hi, ps_hi])


def tracking_terminal(c_t: HPolytope, l_n_f: np.ndarray, w_switch: GeneratorSet) -> HPolytope:
    """C_t - [L_N F; 0] W_hat(eps_i, eps_j): the pair's terminal set over (p, v, u, p_s)."""
    return c_t.pontryagin(w_switch.mapped(lift(l_n_f)))


def steady_states_for(terminal: HPolytope, z: np.ndarray, tol: float = 1e-9) -> tuple[float, float] | None:
    """The interval of p_s with (z, p_s) in the terminal set (None: empty), from its rows
    a_i p_s <= b_i = h_i - H_i[:3] z."""
    a, b = terminal.H[:, PS_COLUMN], terminal.h - terminal.H[:, :PS_COLUMN] @ z
    if np.any((np.abs(a) <= 1e-12) & (b < -tol)):
        return None
    up = b[a > 1e-12] / a[a > 1e-12]
    down = b[a < -1e-12] / a[a < -1e-12]
    lo = float(down.max()) if down.size else -np.inf
    hi = float(up.min()) if up.size else np.inf
    return (lo, hi) if lo <= hi + tol else None


def admits_hover(terminal: HPolytope, p_m: float, tol: float = 1e-9) -> bool:
    """Whether hovering at p_m, z = (p_m, 0, 0), lies in the terminal set for some p_s."""
    return steady_states_for(terminal, np.array([p_m, 0.0, 0.0]), tol) is not None
