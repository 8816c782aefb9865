"""Tightened constraint sets Z_j(eps_k, eps) of eq. (13) of the report, per axis.

Z is a box, every disturbance set is centred and symmetric, so each Z_j is the box Z
shrunk by a margin per coordinate (p, v, u):

  Z_0(eps_k)        = Z - F E(eps_k)                                          (13a)
  Z_{j+1}(eps_k,eps) = Z_j(eps, eps) - L_j F W_hat(eps_k, eps)                 (13b)
                    = Z - F E(eps) - sum_{l<j} L_l F W_hat(eps,eps) - L_j F W_hat(eps_k,eps)

with L_j = (A_hat + B_hat K)^j (eq. 14-15).
"""
from __future__ import annotations

import numpy as np

from services.mpc.gains import closed_loop, response_margins
from services.mpc.polytope import GeneratorSet
from services.mpc.sets import AxisModel


def margins(am: AxisModel, k: np.ndarray, w_same: GeneratorSet, w_switch: GeneratorSet,
            e_k_r: np.ndarray, e_r: np.ndarray, horizon: int) -> np.ndarray:
    """(horizon + 1, 3): the margin of Z_j(eps_k, eps) for j = 0..N (eq. 13)."""
    phi = closed_loop(am, k)
    same = response_margins(phi, am.f_hat, w_same, horizon)
    switch = response_margins(phi, am.f_hat, w_switch, horizon)
    out = np.zeros((horizon + 1, 3))
    out[0, :2] = e_k_r
    cum = np.zeros(3)
    for j in range(1, horizon + 1):
        out[j, :2] = e_r
        out[j] += cum + switch[j - 1]
        cum += same[j - 1]
    return out


def tightened_boxes(lo: np.ndarray, hi: np.ndarray, margin: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(lo_j, hi_j) arrays (horizon + 1, 3) of the shrunk boxes."""
    return lo[None, :] + margin, hi[None, :] - margin
