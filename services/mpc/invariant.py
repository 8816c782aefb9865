"""Terminal sets of eq. (16)-(17): a robust control-invariant set C(delta, eps) and
Z_f(eps_k, eps) = C - L_N F W_hat(eps_k, eps).

C is the maximal robust positively invariant set of z+ = Phi z + L_N F w_hat
(Phi = A_hat + B_hat K, kappa(z) = K z; callers shift coordinates to a hover
equilibrium z_c so that kappa(z) = K (z - z_c)) inside Z_N(eps, eps), computed by the
standard iterative algorithm (Kolmanovsky & Gilbert 1998): add the rows
H Phi^i z <= h - sum_{l<i} h_{Phi^l L_N F W_hat}(H) for i = 1, 2, ... until all new
rows are redundant. The next input K z lies in U_N because the next z (whose last
coordinate is that input) must lie in C, a subset of Z_N.
"""
from __future__ import annotations

import numpy as np

from services.mpc.polytope import GeneratorSet, HPolytope


class EmptySetError(ValueError):
    """A tightened or terminal set is empty: the mode cannot be used robustly."""


def robust_invariant(phi: np.ndarray, dist: GeneratorSet, lo: np.ndarray, hi: np.ndarray,
                     max_iter: int = 400) -> HPolytope:
    """Maximal RPI set of z+ = Phi z + d, d in dist, inside the box [lo, hi]."""
    base = HPolytope.box(lo, hi)
    rows, rhs = [base.H], [base.h]
    current = base
    power = np.eye(phi.shape[0])
    reach = np.zeros(base.h.size)
    for _ in range(max_iter):
        reach = reach + dist.mapped(power).support(base.H)
        power = phi @ power
        new_h = base.h - reach
        new_rows = base.H @ power
        redundant = all(current.support(new_rows[i]) <= new_h[i] + 1e-9
                        for i in range(new_h.size))
        if redundant:
            return current.without_redundant()
        rows.append(new_rows)
        rhs.append(new_h)
        current = HPolytope(np.vstack(rows), np.concatenate(rhs))
        if current.is_empty():
            raise EmptySetError("robust invariant set is empty")
    raise EmptySetError(f"invariant-set iteration did not converge in {max_iter} steps")


def terminal_set(c_set: HPolytope, l_n: np.ndarray, f_hat: np.ndarray,
                 w_switch: GeneratorSet) -> HPolytope:
    """Z_f(eps_k, eps) = C(delta, eps) - L_N F W_hat(eps_k, eps) (eq. 16)."""
    return c_set.pontryagin(w_switch.mapped(l_n @ f_hat))
