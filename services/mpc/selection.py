"""Latency-aware contract selection (ours, beyond the report): rank horizon modes by
their expected closed-loop cost, not by the nominal one.

Algorithm 1 ranks mode j by J*_j + alpha (N+1) power_j, the cost of a disturbance-free
prediction; a known constant delay costs almost nothing there (B1/B2 absorb it), so the
rule cannot see that a short delay rejects disturbances better. The value of latency is
in the stochastic part of the delay-augmented LQG problem of mode j (per axis,
z = (p, v, u_prev), z+ = A_hat z + B_hat u + F w, u = K z_hat, z_hat = z + F e):

  E[stage cost] = tr(P_j F Sigma_w F')  +  tr(G_j F Sigma_e,j F'),
  P_j = DARE(A_hat(delta_j), B_hat(delta_j), Q~, R),  K_j its gain,
  G_j = K_j' (R + B_hat' P_j B_hat) K_j                 (the cost of acting on e)

(the certainty-equivalence decomposition of the LQG cost: the first term is the LQR's
cost of the process noise under the delay of mode j, the second the cost the estimate's
error eps_j adds through the feedback). Sigma_w is the measured acceleration residual's
(config.latency_noise_rms_mps2 per axis: what the hover model misses, e.g. the attitude lag),
or else the process noise W of eq. (2) (uniform, std r / sqrt 3), Sigma_e,j = diag(sigma_p^2,
sigma_v^2) of mode j from the profile. Summed over the N + 1 stages of the horizon like
the power term, the per-mode constant

  c_j = (N + 1) sum_axes [tr(P_j F Sigma_w F') + tr(G_j F Sigma_e,j F')]

is added to J*_j; the robust constraints and Algorithm 1's argmin are RAMPC's.
"""
from __future__ import annotations

import numpy as np

from schemas.profile import Mode
from services.mpc.config import MpcConfig
from services.mpc.gains import lqr_gain, stage_weights
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design
from services.mpc.sets import AxisModel, error_box, process_noise


def noise_covariance(config: MpcConfig, period_s: float, axis: int) -> np.ndarray:
    """Sigma_w (2x2) in x = (p, v) of one axis: an acceleration residual of rms a over a frame
    moves (p, v) by (a T^2/2, a T), a = config.latency_noise_rms_mps2[axis]; when that is 0,
    W's (eq. 2): sum over generators of M diag(s^2) M'."""
    a = config.latency_noise_rms_mps2[axis]
    if a > 0.0:
        return np.diag(np.square([a * period_s ** 2 / 2.0, a * period_s]))
    return sum(((g.m * g.s ** 2) @ g.m.T for g in process_noise(config, period_s).gens), np.zeros((2, 2)))


def stage_noise_cost(am: AxisModel, weights: tuple[np.ndarray, float], sigma_w: np.ndarray,
                     sigma_e: np.ndarray) -> tuple[float, float]:
    """(tr(P F Sigma_w F'), tr(G F Sigma_e F')) of one axis (module doc)."""
    k, p = lqr_gain(am, *weights)
    b = am.b_hat
    g = (weights[1] + b @ p @ b) * np.outer(k, k)
    f = am.f_hat
    return float(np.trace(p @ f @ sigma_w @ f.T)), float(np.trace(g @ f @ sigma_e @ f.T))


def mode_noise_cost(design: Design, j: int, mode: Mode, config: MpcConfig) -> float:
    """c_j of the module doc (without the N + 1 factor)."""
    total = 0.0
    for axis, am in enumerate(design.modes[j].axes):
        sigma_w = noise_covariance(config, design.period_s, axis)
        weights = stage_weights((config.cost.q_pos[axis], config.cost.q_vel[axis]),
                                config.cost.r_input[AXIS_INPUT[axis]])
        sigma_e = np.diag(error_box(config.errors, mode, axis)[1] ** 2)
        total += sum(stage_noise_cost(am, weights, sigma_w, sigma_e))
    return total


def latency_costs(design: Design, modes: list[Mode], config: MpcConfig) -> np.ndarray:
    """Per-mode constants c_j added to J*_j (module doc), in the design's mode order."""
    return (design.horizon + 1) * np.array([mode_noise_cost(design, j, m, config)
                                            for j, m in enumerate(modes)])
