"""Exact discretisation of eq. (2) of the report and the augmented model of eq. (10)-(11).

With Gamma(t) = integral_0^t e^{A_c s} ds B_c (from one block matrix exponential):
A = e^{A_c T}, B2(delta) = integral_delta^T e^{A_c (T-t)} B_c dt = Gamma(T - delta),
B1(delta) = integral_0^delta e^{A_c (T-t)} B_c dt = Gamma(T) - Gamma(T - delta).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def phi_gamma(a_c: np.ndarray, b_c: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A_c t}, integral_0^t e^{A_c s} ds B_c) via expm([[A_c, B_c], [0, 0]] t)."""
    from scipy.linalg import expm  # offline design only: the MPC node loads cached sets
    n, m = b_c.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a_c
    block[:n, n:] = b_c
    e = expm(block * t_s)
    return e[:n, :n], e[:n, n:]


@dataclass(frozen=True)
class DelayModel:
    """x_{k+1} = A x_k + B1 u_{k-1} + B2 u_k (eq. 2) for one delay delta [s], period T [s]."""

    period_s: float
    delta_s: float
    a: np.ndarray
    b1: np.ndarray
    b2: np.ndarray

    def augmented(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_hat, B_hat, F_hat) of eq. (11) for z = [x; u_{k-1}]."""
        n, m = self.b1.shape
        a_hat = np.zeros((n + m, n + m))
        a_hat[:n, :n] = self.a
        a_hat[:n, n:] = self.b1
        b_hat = np.vstack([self.b2, np.eye(m)])
        f_hat = np.vstack([np.eye(n), np.zeros((m, n))])
        return a_hat, b_hat, f_hat


def discretise(a_c: np.ndarray, b_c: np.ndarray, period_s: float, delta_s: float) -> DelayModel:
    """Eq. (2): A, B1(delta), B2(delta); requires 0 <= delta <= T."""
    if not 0.0 <= delta_s <= period_s:
        raise ValueError(f"delta_s = {delta_s} must lie in [0, T = {period_s}]")
    a, gamma_t = phi_gamma(a_c, b_c, period_s)
    _, gamma_rest = phi_gamma(a_c, b_c, period_s - delta_s)
    return DelayModel(period_s, delta_s, a, gamma_t - gamma_rest, gamma_rest)
