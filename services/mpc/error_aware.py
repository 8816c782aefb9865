"""Error-aware contract selection (ours, beyond the report).

RAMPC's per-mode cost is the nominal cost: it sees accuracy only through the tightening
and speed only through B1/B2. Here each mode j also pays the expected tracking cost its
estimation error causes over the horizon, under the candidate feedback K_j acting on the
noisy estimate (the output-feedback deviation of the true state from the nominal):

  d_{l+1} = Phi d_l - B_hat K F e_l,   u-deviation K (d_l - F e_l),
  S_0 = F Sigma_e F',  S_{l+1} = Phi S_l Phi' + B_hat K F Sigma_e F' K' B_hat',
  cost_j = sum_{l=0}^{N} trace(Q~ S_l) + trace(R K (S_l + F Sigma_e F') K'),

per axis with Sigma_e = diag(sigma_p^2, sigma_v^2) from the profile. It is linear in
Sigma_e, so with zero error terms it is zero and the selection is exactly RAMPC; the
robust constraints are those of RAMPC.
"""
from __future__ import annotations

import numpy as np

from schemas.profile import Mode
from services.mpc.config import MpcConfig
from services.mpc.gains import closed_loop
from services.mpc.model import AXIS_INPUT
from services.mpc.modesets import Design
from services.mpc.qp import cost_matrices
from services.mpc.sets import error_box


def mode_error_cost(design: Design, j: int, mode: Mode, config: MpcConfig) -> float:
    """Expected error-induced cost of horizon mode j (see module doc)."""
    q_mat, r_mat = cost_matrices(config)
    md = design.modes[j]
    total = 0.0
    for axis, am in enumerate(md.axes):
        k = md.gains[axis]
        phi = closed_loop(am, k)
        sig = np.diag(error_box(config.errors, mode, axis)[1] ** 2)
        fsf = am.f_hat @ sig @ am.f_hat.T
        bk = np.outer(am.b_hat, k)
        drive = bk @ fsf @ bk.T
        q_t = np.zeros((3, 3))
        q_t[0, 0] = q_mat[axis, axis]
        q_t[1, 1] = q_mat[3 + axis, 3 + axis]
        r = r_mat[AXIS_INPUT[axis], AXIS_INPUT[axis]]
        s = fsf.copy()
        for _ in range(design.horizon + 1):
            total += float(np.trace(q_t @ s) + r * (k @ (s + fsf) @ k))
            s = phi @ s @ phi.T + drive
    return total


def error_costs(design: Design, modes: list[Mode], config: MpcConfig) -> np.ndarray:
    """Per-mode extra cost, scaled by config.error_aware_weight."""
    return config.error_aware_weight * np.array(
        [mode_error_cost(design, j, m, config) for j, m in enumerate(modes)])
