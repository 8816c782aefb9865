"""Safety fallbacks (DESIGN.md §6, issue 6): an infeasible or failed QP never emits garbage.

Order: the previous optimal input sequence shifted by the steps since it was computed;
then the candidate feedback law u = K (z - z_ref) of the current mode; the result is
always clamped to U. A NaN / inf estimate yields no setpoint at all (flag only).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.mpc.config import MpcConfig
from services.mpc.model import AXIS_INPUT


def input_bounds(config: MpcConfig) -> tuple[np.ndarray, np.ndarray]:
    """U as (lo, hi) over [roll, pitch, thrust_accel]."""
    t = config.inputs.tilt_max_rad
    return (np.array([-t, -t, config.inputs.thrust_accel_min_mps2]),
            np.array([t, t, config.inputs.thrust_accel_max_mps2]))


#: clipping by less than this (the QP's solver tolerance scale) is not reported
CLAMP_REPORT_TOL = 1e-3


def clamp_input(u: np.ndarray, config: MpcConfig,
                bounds: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, bool]:
    """(u clamped to U, whether clamping changed it by more than CLAMP_REPORT_TOL).
    u_0 may sit on the boundary of U (Z_1 does not tighten u), so OSQP's tolerance-level
    excursions are clipped silently. bounds: input_bounds(config), when the caller keeps it."""
    lo, hi = input_bounds(config) if bounds is None else bounds
    out = np.minimum(np.maximum(u, lo), hi)
    return out, bool((np.abs(out - u) > CLAMP_REPORT_TOL).any())


def estimate_is_valid(x_hat: np.ndarray) -> bool:
    return x_hat.shape == (6,) and bool(np.isfinite(x_hat).all())


@dataclass
class Plan:
    """The last successful optimal input sequence (N+1, 3) and when it was computed."""

    u: np.ndarray
    frame_seq: int


def shifted_input(plan: Plan | None, frame_seq: int) -> np.ndarray | None:
    """u_{k|k0} of the last plan (k0 = plan.frame_seq), or None when it ran out."""
    if plan is None:
        return None
    age = frame_seq - plan.frame_seq
    if age < 1 or age >= plan.u.shape[0]:
        return None
    return plan.u[age].copy()


def feedback_input(gains: np.ndarray, x_hat: np.ndarray, u_prev: np.ndarray,
                   ref: np.ndarray) -> np.ndarray:
    """Candidate law per axis: u_axis = K_axis (p - p_ref, v - v_ref, u_prev_axis)."""
    u = np.zeros(3)
    for axis in range(3):
        inp = AXIS_INPUT[axis]
        z = np.array([x_hat[axis] - ref[axis], x_hat[3 + axis] - ref[3 + axis], u_prev[inp]])
        u[inp] = gains[axis] @ z
    return u
