"""SAMPC constraint back-offs (the report's Section VI and Appendix XI), per axis.

For step j and coordinate c of z = (p, v, u), lambda_j is the deviation of the true
state from the nominal one, c' (sum_{m<j} L_{j-1-m} F w_hat_m + F e_j) (eq. 22). Its
terms are NOT independent: w_hat_m = w_m + A e_m - e_{m+1} and w_hat_{m+1} share e_{m+1}
(and the last one shares e_j with the measurement term, which cancels it). Hoeffding and
Bernstein need independent terms, so lambda_j is written out on independent primitive
variables (primitives()):

- "independent" error model: the process noise w_m (W) and the errors e_m, iid per
  frame (E(eps_k) for m = 0, E(eps) after);
- "increment" error model: w_m, the first error e_0 (E(eps_k)) and the increments
  d_m = e_{m+1} - e_m (D(eps_k, eps) for m = 0, D(eps, eps) after), e_m = e_0 + sum_{n<m} d_n;

each one a bounded 2-vector with independent coordinates (|xi| <= r, std s). The
back-off gamma_j with P(lambda_j > gamma_j) <= zeta_i then comes from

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
from services.mpc.sets import AxisModel, error_set, increment_set, process_noise, w_hat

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


#: a linear combination of primitives: (primitive index, 2x2 map into the axis's x-space)
Combo = list[tuple[int, np.ndarray]]


def primitives(kind: str, am: AxisModel, process: GeneratorSet, e_k: GeneratorSet, e: GeneratorSet,
               d_k: GeneratorSet, d: GeneratorSet, horizon: int
               ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[Combo], list[Combo]]:
    """(primitives as (r, s), w_hat_m for m = 0..N-1, e_j for j = 0..N) on independent
    primitive variables (module doc); the sets are single-generator boxes in x-space."""
    box = lambda g: (g.gens[0].r, g.gens[0].s)          # noqa: E731
    eye, n = np.eye(2), horizon
    prims = [box(process)] * n                           # w_0 .. w_{N-1}
    if kind == "independent":
        prims += [box(e_k)] + [box(e)] * n               # e_0 .. e_N
        err = [[(n + j, eye)] for j in range(n + 1)]
    else:
        prims += [box(e_k), box(d_k)] + [box(d)] * (n - 1)   # e_0, d_0 .. d_{N-1}
        err = [[(n, eye)] + [(n + 1 + m, eye) for m in range(j)] for j in range(n + 1)]
    w_hat = [[(m, eye)] + [(i, am.a @ t) for i, t in err[m]] + [(i, -t) for i, t in err[m + 1]]
             for m in range(n)]
    return prims, w_hat, err


def deviation_terms(powers: list[np.ndarray], w_hat: list[Combo], err: list[Combo], j: int,
                    c: np.ndarray, n_prims: int) -> np.ndarray:
    """(n_prims, 2): the coefficient rows of lambda_j = c' (sum_{m<j} L_{j-1-m} F w_hat_m + F e_j)."""
    coef = np.zeros((n_prims, 2))
    for m in range(j):
        for i, t in w_hat[m]:
            coef[i] += c @ powers[j - 1 - m] @ t
    for i, t in err[j]:
        coef[i] += c @ powers[0] @ t
    return coef


def gamma_sequence(am: AxisModel, k: np.ndarray, w_same: GeneratorSet,
                   prims: list[tuple[np.ndarray, np.ndarray]], w_hat: list[Combo], err: list[Combo],
                   horizon: int, zeta_i: float, bound: str) -> np.ndarray:
    """(horizon + 1, 3): gamma~_j per coordinate (eq. 22-33), on the primitives."""
    phi = closed_loop(am, k)
    powers = [np.linalg.matrix_power(phi, i) @ am.f_hat for i in range(horizon + 1)]
    r = np.concatenate([p[0] for p in prims])
    s = np.concatenate([p[1] for p in prims])
    out = np.zeros((horizon + 1, 3))
    for comp in range(3):
        c = np.eye(3)[comp]
        kappa = np.array([w_same.mapped(p).support(c[None, :])[0] for p in powers])
        gam = np.array([backoff([deviation_terms(powers, w_hat, err, j, c, len(prims)).ravel()], [r], [s],
                                zeta_i, bound) for j in range(horizon + 1)])
        for j in range(horizon + 1):
            cands = [gam[j]] + [gam[j - q] + kappa[j - q:j].sum() for q in range(1, j)]
            out[j, comp] = max(cands)
    return out


def axis_primitives(config: MpcConfig, am: AxisModel, mk: Mode, m: Mode, axis: int, period_s: float
                    ) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[Combo], list[Combo]]:
    """primitives() of one axis and mode pair, from the config's error model."""
    errors = config.errors
    return primitives(errors.kind, am, process_noise(config, period_s), error_set(errors, mk, axis),
                      error_set(errors, m, axis), increment_set(config, mk, m, axis),
                      increment_set(config, m, m, axis), config.horizon_steps)


def sampc_margins(config: MpcConfig, period_s: float) -> MarginFn:
    """MarginFn for build_design(kind="stochastic")."""
    zeta_i = config.sampc.zeta / N_ROWS_Z

    def fn(am: AxisModel, k: np.ndarray, mk: Mode, m: Mode, axis: int) -> np.ndarray:
        return gamma_sequence(am, k, w_hat(config, am, m, m, axis, period_s),
                              *axis_primitives(config, am, mk, m, axis, period_s),
                              config.horizon_steps, zeta_i, config.sampc.bound)
    return fn
