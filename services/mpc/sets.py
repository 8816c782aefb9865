"""The constraint and disturbance sets of the report's Appendix X, per world axis.

All sets are products over the axes n, e, d (boxes in X, U, W and E), and the model
decouples per axis, so each axis is handled alone: augmented state z = [p, v, u_prev]
(eq. 10), input u, x = [p, v].

- Z = X x U (eq. 10): a box per axis (flight volume, speed, tilt or thrust).
- W: the process noise of eq. (2) for an acceleration disturbance |w_c| <= a, contained
  in the box [a T^2 / 2, a T] (an outer bound of the exact integral).
- E(eps): |e_p| <= eps_m, |e_v| <= eps_vel (the profile's bounds, inf-norm per axis; with
  errors.source = "fused" the fused state's per-axis bounds, FusedContract).
- W_hat(eps_k, eps) (eq. 9): "independent" = W + A E(eps_k) + (-E(eps)) as in the report;
  "increment" = W + (A - I) E(eps_k) + (-D(eps_k, eps)) (see config.ErrorModel).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.profile import FusedContract, Mode
from services.mpc.config import ErrorModel, MpcConfig
from services.mpc.discretisation import DelayModel
from services.mpc.model import AXIS_INPUT
from services.mpc.polytope import Generator, GeneratorSet

AXES = ("n", "e", "d")


@dataclass(frozen=True)
class AxisModel:
    """One axis of eq. (10)-(11): a (2x2), b1, b2 (2,), and the augmented 3-state model."""

    a: np.ndarray
    b1: np.ndarray
    b2: np.ndarray

    @property
    def a_hat(self) -> np.ndarray:
        out = np.zeros((3, 3))
        out[:2, :2] = self.a
        out[:2, 2] = self.b1
        return out

    @property
    def b_hat(self) -> np.ndarray:
        return np.array([self.b2[0], self.b2[1], 1.0])

    @property
    def f_hat(self) -> np.ndarray:
        return np.vstack([np.eye(2), np.zeros((1, 2))])


def axis_model(model: DelayModel, axis: int) -> AxisModel:
    """Extract axis (0 n, 1 e, 2 d) of the 6-state model."""
    idx = [axis, 3 + axis]
    inp = AXIS_INPUT[axis]
    return AxisModel(model.a[np.ix_(idx, idx)], model.b1[idx, inp], model.b2[idx, inp])


def z_box(config: MpcConfig, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Z = X x U for one axis as (lo, hi) over (p, v, u)."""
    vol, lim = config.volume, config.inputs
    p_lo, p_hi = [(vol.north_min_m, vol.north_max_m), (vol.east_min_m, vol.east_max_m),
                  (-vol.altitude_max_m, -vol.altitude_min_m)][axis]
    u_lo, u_hi = ((-lim.tilt_max_rad, lim.tilt_max_rad) if axis < 2
                  else (lim.thrust_accel_min_mps2, lim.thrust_accel_max_mps2))
    s = vol.speed_max_mps
    return np.array([p_lo, -s, u_lo]), np.array([p_hi, s, u_hi])


def error_box(errors: ErrorModel, mode: Mode, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """E(eps) half-widths (eps_p, eps_v) and stds (sigma_p, sigma_v) for one axis: the
    estimator's contract, or (errors.source = "fused") the fused state's (FusedContract)."""
    if errors.source == "fused":
        f = fused_contract(mode)
        return (np.array([f.epsilon_m[axis], f.epsilon_vel_mps[axis]]),
                np.array([f.sigma_m[axis], f.sigma_vel_mps[axis]]))
    return (np.array([mode.epsilon_m, mode.epsilon_vel_mps]),
            np.array([mode.sigma_m[axis], mode.sigma_vel_mps[axis]]))


class MissingFusedContract(ValueError):
    """errors.source = "fused" with a profile mode that has no [modes.fused]."""


def fused_contract(mode: Mode) -> FusedContract:
    """The mode's profiled fused contract; MissingFusedContract naming the mode when it has none."""
    if mode.fused is None:
        raise MissingFusedContract(f"mode {mode.id} has no fused contract ([modes.fused]) but errors.source = "
                         f"'fused': profile it (contractflight profile fused) or set errors.source = 'estimator'")
    return mode.fused


def process_noise(config: MpcConfig, period_s: float) -> GeneratorSet:
    """W of eq. (2) for |w_c| <= a: the box [a T^2/2, a T], uniform std (r / sqrt 3)."""
    a = config.errors.process_accel_mps2
    r = np.array([a * period_s**2 / 2.0, a * period_s])
    return GeneratorSet((Generator(np.eye(2), r, r / np.sqrt(3.0)),))


def error_set(errors: ErrorModel, mode: Mode, axis: int) -> GeneratorSet:
    r, s = error_box(errors, mode, axis)
    return GeneratorSet((Generator(np.eye(2), r, s),))


def increment_bound(errors: ErrorModel, mode: Mode, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """(bound, std) of one mode's per-frame error increment |e_{k+1} - e_k| over (p, v): the
    fractions f_i of its eps (and sigma), or the fused contract's measured increments
    (std: the bound / sqrt 3, a uniform increment)."""
    if errors.source == "fused":
        f = fused_contract(mode)
        d = np.array([f.increment_m[axis], f.increment_vel_mps[axis]])
        return d, d / np.sqrt(3.0)
    r, s = error_box(errors, mode, axis)
    frac = np.array([errors.pos_increment_fraction, errors.vel_increment_fraction])
    return frac * r, frac * s


def increment_set(config: MpcConfig, mode_k: Mode, mode: Mode, axis: int) -> GeneratorSet:
    """D(eps_k, eps): |e_{k+1} - e_k|_i <= max(d_k, d)_i + (eps_k - eps)_i^+, d a mode's
    increment bound (increment_bound)."""
    errors = config.errors
    r_k, r = error_box(errors, mode_k, axis)[0], error_box(errors, mode, axis)[0]
    (d_k, s_k), (d_m, s_m) = increment_bound(errors, mode_k, axis), increment_bound(errors, mode, axis)
    d = np.maximum(d_k, d_m) + np.maximum(r_k - r, 0.0)
    return GeneratorSet((Generator(np.eye(2), d, np.maximum(s_k, s_m)),))


def w_hat(config: MpcConfig, am: AxisModel, mode_k: Mode | None, mode: Mode | None,
          axis: int, period_s: float) -> GeneratorSet:
    """W_hat(eps_k, eps) of eq. (9) in the x-space of one axis. None = no estimation error."""
    w = process_noise(config, period_s)
    if mode_k is None or mode is None:
        return w
    if config.errors.kind == "independent":
        return (w + error_set(config.errors, mode_k, axis).mapped(am.a)
                + error_set(config.errors, mode, axis).mapped(-np.eye(2)))
    return (w + error_set(config.errors, mode_k, axis).mapped(am.a - np.eye(2))
            + increment_set(config, mode_k, mode, axis).mapped(-np.eye(2)))
