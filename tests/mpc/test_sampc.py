"""SAMPC back-offs on independent primitive variables, checked against a Monte Carlo
simulation of the true closed loop (not of the back-off's own algebra): the state z_j of
z+ = A_hat z + B_hat K z_hat + F w, z_hat = z - F e (the nominal at zero, z_hat_0 = 0),
with the process noise, the errors (iid per frame, or a first error plus bounded
increments) drawn uniform with the profile's stds (inside their bounds).

- the variance of lambda_j that the bounds use equals the simulated one (5 %); the old
  sum over the W_hat sets as if their terms were independent does not (it double counts
  the shared errors): the check can fail;
- every row's simulated exceedance P(c' z_j > gamma_j) is at most zeta_i (Hoeffding and
  Bernstein, zeta = 0.05 over 18 rows), up to the Monte Carlo error.
"""
from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.mpc.gains import closed_loop
from services.mpc.sampc import N_ROWS_Z, axis_primitives, backoff, deviation_terms
from services.mpc.sets import error_set, increment_set, process_noise, w_hat

SAMPLES = 40000


def uniform(rng, r, s, n):
    """n draws of independent coordinates, uniform on [-sqrt(3) s, sqrt(3) s] (std s), inside [-r, r]."""
    assert np.all(np.sqrt(3.0) * s <= r + 1e-12)
    return rng.uniform(-1.0, 1.0, (n, r.size)) * np.sqrt(3.0) * s


def simulate(kind, config, am, k, mk, m, axis, period, horizon, rng):
    """(SAMPLES, horizon + 1, 3): z_j - z_nom_j of the true closed loop (module doc)."""
    box = lambda g: (g.gens[0].r, g.gens[0].s)            # noqa: E731
    w = [uniform(rng, *box(process_noise(config, period)), SAMPLES) for _ in range(horizon)]
    if kind == "independent":
        e = [uniform(rng, *box(error_set(config.errors, mk if j == 0 else m, axis)), SAMPLES)
             for j in range(horizon + 1)]
    else:
        e = [uniform(rng, *box(error_set(config.errors, mk, axis)), SAMPLES)]
        for j in range(horizon):
            d = increment_set(config, mk, m, axis) if j == 0 else increment_set(config, m, m, axis)
            e.append(e[-1] + uniform(rng, *box(d), SAMPLES))
    f = am.f_hat
    z = e[0] @ f.T
    out = [z]
    for j in range(horizon):
        u = (z - e[j] @ f.T) @ k
        z = z @ am.a_hat.T + np.outer(u, am.b_hat) + w[j] @ f.T
        out.append(z)
    return np.stack(out, axis=1)


@pytest.mark.parametrize("kind", ["increment", "independent"])
def test_the_backoffs_variance_is_the_closed_loops_and_the_risk_holds(robust, profile, config, kind):
    cfg = msgspec.structs.replace(config, errors=msgspec.structs.replace(config.errors, kind=kind),
                                  sampc=msgspec.structs.replace(config.sampc, zeta=0.05))
    modes = profile.usable_modes()
    mk, m, j_mode, axis = modes[0], modes[3], 3, 0
    md = robust.modes[j_mode]
    am, k, period, n = md.axes[axis], md.gains[axis], robust.period_s, cfg.horizon_steps
    prims, wh, err = axis_primitives(cfg, am, mk, m, axis, period)
    r = np.concatenate([p[0] for p in prims])
    s = np.concatenate([p[1] for p in prims])
    sim = simulate(kind, cfg, am, k, mk, m, axis, period, n, np.random.default_rng(1))
    phi = closed_loop(am, k)
    powers = [np.linalg.matrix_power(phi, i) @ am.f_hat for i in range(n + 1)]
    zeta_i = cfg.sampc.zeta / N_ROWS_Z
    old_off = 0
    for comp in range(3):
        c = np.eye(3)[comp]
        for j in range(1, n + 1):
            a = deviation_terms(powers, wh, err, j, c, len(prims)).ravel()
            lam = sim[:, j, comp]
            assert np.isclose(float((a * s) @ (a * s)), lam.var(), rtol=0.05), (comp, j)
            for bound in ("hoeffding", "bernstein"):
                gamma = backoff([a], [r], [s], zeta_i, bound)
                tol = 3.0 * np.sqrt(zeta_i / SAMPLES) + 1e-12
                assert np.mean(lam > gamma + 1e-12) <= zeta_i + tol, (bound, comp, j)
            # the old terms: every W_hat set's generators (and E) as if independent
            old = [c @ powers[i] @ g.m for i in range(j)
                   for g in (w_hat(cfg, am, mk if i == j - 1 else m, m, axis, period)).gens]
            old_s = [g.s for i in range(j) for g in w_hat(cfg, am, mk if i == j - 1 else m, m, axis, period).gens]
            e_m = error_set(cfg.errors, m, axis).gens[0]
            old_var = sum(float(((o * sd) ** 2).sum()) for o, sd in zip(old, old_s, strict=True)) \
                + float((((c @ powers[0] @ e_m.m) * e_m.s) ** 2).sum())
            old_off += not np.isclose(old_var, lam.var(), rtol=0.2)
    assert old_off > 0      # the independence assumption of the old terms is visibly wrong
