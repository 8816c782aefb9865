"""SAMPC constraint back-offs (the report's Section VI and Appendix XI), per axis.

For step j and coordinate c of z = (p, v, u), lambda_j = c' sum_{l<j} L_l F w_hat_{j-l}
- c' F e_j (eq. 22) is a sum of independent bounded terms (each generator coordinate of
each W_hat and of E). Its back-off gamma_j with P(lambda_j > gamma_j) <= zeta_i comes from

- Chebyshev (eq. 25): gamma = sigma sqrt((1 - zeta_i) / zeta_i);
- Hoeffding (eq. 27): gamma = sqrt(sum_v (b_v - a_v)^2 log(1/zeta_i) / 2);
- Bernstein (eq. 29): gamma = (-c1 + sqrt(c1^2 - 4 c2)) / 2 with c1 = -(2/3) M log(1/zeta_i),
  c2 = -2 log(1/zeta_i) sum_v sigma_v^2 (eq. 28 solved for gamma; the report's c1 drops M);

each capped by the worst case sum_v |a_v| r_v (a bound that holds with probability 1).
Recursive feasibility (eq. 30-33): kappa_l = max_{w in W_hat} c' L_l F w (eq. 31) and
gamma~_j = max_r (gamma_{j-r} + sum_{l=j-r}^{j-1} kappa_l) (the column maxima of eq. 32).
The risk zeta is split evenly over the 18 rows of Z = X x U (eq. 20).
"""
from __future__ import annotations

import math

import numpy as np

from schemas.profile import Mode
from services.mpc.config import MpcConfig
from services.mpc.gains import closed_loop
from services.mpc.modesets import MarginFn
from services.mpc.polytope import GeneratorSet
from services.mpc.sets import AxisModel, error_set, w_hat

N_ROWS_Z = 18


def backoff(coef: list[np.ndarray], bounds: list[np.ndarray], stds: list[np.ndarray],
            zeta_i: float, bound: str) -> float:
    """gamma for lambda = sum_v a_v xi_v, |xi_v| <= r_v, std(xi_v) = s_v (eq. 25/27/29)."""
    a = np.concatenate(coef) if coef else np.zeros(0)
    r = np.concatenate(bounds) if bounds else np.zeros(0)
    s = np.concatenate(stds) if stds else np.zeros(0)
    worst = float(np.abs(a) @ r)
    var = float((a * s) @ (a * s))
    log_z = math.log(1.0 / zeta_i)
    if bound == "chebyshev":
        gamma = math.sqrt(var) * math.sqrt((1.0 - zeta_i) / zeta_i)
    elif bound == "hoeffding":
        gamma = math.sqrt(float(((2.0 * np.abs(a) * r) ** 2).sum()) * log_z / 2.0)
    else:
        m = float(np.max(np.abs(a) * r)) if a.size else 0.0
        c1, c2 = -(2.0 / 3.0) * m * log_z, -2.0 * log_z * var
        gamma = 0.5 * (-c1 + math.sqrt(c1 * c1 - 4.0 * c2))
    return min(gamma, worst)


def _terms(w: GeneratorSet, t: np.ndarray, c: np.ndarray):
    """Per-variable (a_v, r_v, s_v) of c' t w for a generator set w."""
    return [(c @ t @ g.m, g.r, g.s) for g in w.gens]


def gamma_sequence(am: AxisModel, k: np.ndarray, w_same: GeneratorSet, w_switch: GeneratorSet,
                   e_k: GeneratorSet, e: GeneratorSet, horizon: int, zeta_i: float,
                   bound: str) -> np.ndarray:
    """(horizon + 1, 3): gamma~_j per coordinate (eq. 22-33)."""
    phi = closed_loop(am, k)
    powers = [np.linalg.matrix_power(phi, i) @ am.f_hat for i in range(horizon + 1)]
    out = np.zeros((horizon + 1, 3))
    for comp in range(3):
        c = np.eye(3)[comp]
        kappa = np.array([w_same.mapped(p).support(c[None, :])[0] for p in powers])
        gam = np.zeros(horizon + 1)
        for j in range(horizon + 1):
            terms = _terms(e_k if j == 0 else e, -am.f_hat, c)
            for i in range(j):
                terms += _terms(w_switch if i == j - 1 else w_same, powers[i], c)
            a, r, s = zip(*terms, strict=True)
            gam[j] = backoff(list(a), list(r), list(s), zeta_i, bound)
        for j in range(horizon + 1):
            cands = [gam[j]] + [gam[j - r] + kappa[j - r:j].sum() for r in range(1, j)]
            out[j, comp] = max(cands)
    return out


def sampc_margins(config: MpcConfig, period_s: float) -> MarginFn:
    """MarginFn for build_design(kind="stochastic")."""
    zeta_i = config.sampc.zeta / N_ROWS_Z

    def fn(am: AxisModel, k: np.ndarray, mk: Mode, m: Mode, axis: int) -> np.ndarray:
        return gamma_sequence(am, k, w_hat(config, am, m, m, axis, period_s),
                              w_hat(config, am, mk, m, axis, period_s),
                              error_set(mk, axis), error_set(m, axis),
                              config.horizon_steps, zeta_i, config.sampc.bound)
    return fn
