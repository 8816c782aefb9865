"""The linear plant of eq. (2) with bounded disturbances and contract-respecting estimation
errors (the error model the sets assume), for closed-loop tests of the controller core."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.mpc.config import MpcConfig
from services.mpc.controller import ContractController
from services.mpc.fallback import input_bounds
from services.mpc.sets import error_box, increment_bound, z_box


@dataclass
class Run:
    x: list = field(default_factory=list)
    u: list = field(default_factory=list)
    modes: list = field(default_factory=list)
    flags: list = field(default_factory=list)
    violations: int = 0


def in_x(config: MpcConfig, x: np.ndarray, tol: float = 1e-6) -> bool:
    for axis in range(3):
        lo, hi = z_box(config, axis)
        if not (lo[0] - tol <= x[axis] <= hi[0] + tol and lo[1] - tol <= x[3 + axis] <= hi[1] + tol):
            return False
    return True


def in_u(config: MpcConfig, u: np.ndarray, tol: float = 1e-6) -> bool:
    lo, hi = input_bounds(config)
    return bool(np.all(u >= lo - tol) and np.all(u <= hi + tol))


def _per_axis(fn, ctl: ContractController, mode_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(bound, std) over x = [p_ned, v_ned] from a sets.py function of (errors, mode, axis)."""
    parts = [fn(ctl.config.errors, ctl.profile.mode(mode_id), axis) for axis in range(3)]
    return (np.r_[[p[0][0] for p in parts], [p[0][1] for p in parts]],
            np.r_[[p[1][0] for p in parts], [p[1][1] for p in parts]])


def error_bound(ctl: ContractController, mode_id: int) -> np.ndarray:
    """E(eps) of the mode as the MPC's sets bound it (the config's errors.source)."""
    return _per_axis(error_box, ctl, mode_id)[0]


def simulate(ctl: ContractController, steps: int, rng: np.random.Generator, x0: np.ndarray,
             vertices: bool, refs=None, stochastic: bool = False) -> Run:
    """Closed loop on the true model. Errors (as the config's errors.source bounds them, sets.py):
    |e_{k+1} - e_k| within the increment bound (vertices or uniform), clipped to E(eps_{k+1});
    stochastic: clipped normal with the sets' sigma (independent per frame). w: vertices or uniform in W."""
    cfg = ctl.config
    a = cfg.errors.process_accel_mps2
    t = ctl.period_s
    w_r = np.r_[[a * t * t / 2] * 3, [a * t] * 3]
    x, u_prev, mode = x0.copy(), np.zeros(3), cfg.initial_mode
    e = np.zeros(6)
    run = Run()
    for k in range(steps):
        ref = refs(k) if refs is not None else None
        out = ctl.step(x - e, k * int(t * 1e9), k, mode, u_prev, ref)
        u = out.u
        assert u is not None, f"step {k}: the controller emitted no input ({out.status.flags})"
        if not (in_x(cfg, x) and in_u(cfg, u)):
            run.violations += 1
        run.x.append(x.copy())
        run.u.append(u.copy())
        run.modes.append(mode)
        run.flags.append(list(out.status.flags) + ([out.status.fallback] if out.status.fallback else []))
        model = ctl.design.modes[[m.mode_id for m in ctl.design.modes].index(mode)].model
        if ctl.design.kind == "classical":  # the plant still has the real delay
            from services.mpc.discretisation import discretise
            from services.mpc.model import continuous_model
            model = discretise(*continuous_model(cfg.gravity_mps2), t, ctl.profile.mode(mode).delta_s)
        sign = rng.choice([-1.0, 1.0], 6) if vertices else rng.uniform(-1, 1, 6)
        w = sign * w_r
        x = model.a @ x + model.b1 @ u_prev + model.b2 @ u + w
        new_mode = out.contract.mode_id
        bound = error_bound(ctl, new_mode)
        if stochastic:
            sig = _per_axis(error_box, ctl, new_mode)[1]
            e = np.clip(rng.normal(0.0, sig), -bound, bound)
        else:   # |e_{k+1} - e_k| <= max(d_k, d) (sets.increment_set without the eps drop: clipped below)
            step = np.maximum(_per_axis(increment_bound, ctl, mode)[0], _per_axis(increment_bound, ctl, new_mode)[0])
            r = (rng.choice([-1.0, 1.0], 6) if vertices else rng.uniform(-1, 1, 6)) * step
            e = np.clip(e + r, -bound, bound)
        u_prev, mode = u, new_mode
    return run
