"""filterpy's UnscentedKalmanFilter with the sigma-point functions run over all points at once.

filterpy calls fx and hx once per sigma point and builds the sigma points and the cross
covariance in Python loops. ``BatchedUKF`` keeps filterpy's state (x, P, Q, R, weights,
x_prior/x_post, K, y, S, SI, with filterpy's initial values), its Merwe weights and its
``unscented_transform`` (the same numpy operations, so the same numbers: importing
filterpy imports scipy.stats, ~1.5 s and ~50 MB; tests/fusion/test_batched_ukf.py checks
against filterpy itself), but:

- sigma points: X = [x, x + U_k, x - U_k] with U = chol((n + lambda) P) (upper factor,
  rows U_k), the same points and order as ``MerweScaledSigmaPoints.sigma_points``;
- fx, hx: one numpy call over the (2n+1, n) array (``fx_batch(X) -> (2n+1, n)``);
- cross covariance P_xz = (X - x)^T diag(Wc) (Z - z_hat) in one product;
- sigma points are drawn from the current (x, P) at each update (so several updates in
  a row are each exact), instead of being re-drawn after each predict.

Reference: R. Labbe, "Kalman and Bayesian Filters in Python", ch. 10 (UKF).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

BatchFn = Callable[[np.ndarray], np.ndarray]


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[np.ndarray, np.ndarray]:
    """(Wm, Wc) of Merwe's scaled sigma points, lambda = alpha^2 (n + kappa) - n
    (filterpy ``MerweScaledSigmaPoints._compute_weights``, Labbe eq. 10.10)."""
    lambda_ = alpha**2 * (n + kappa) - n
    c = .5 / (n + lambda_)
    wc = np.full(2 * n + 1, c)
    wm = np.full(2 * n + 1, c)
    wc[0] = lambda_ / (n + lambda_) + (1 - alpha**2 + beta)
    wm[0] = lambda_ / (n + lambda_)
    return wm, wc


def unscented_transform(sigmas: np.ndarray, wm: np.ndarray, wc: np.ndarray,
                        noise_cov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """x = sum_k Wm_k X_k, P = sum_k Wc_k (X_k - x)(X_k - x)^T + noise (filterpy's, Labbe eq. 10.6)."""
    x = np.dot(wm, sigmas)
    y = sigmas - x[np.newaxis, :]
    p = np.dot(y.T, np.dot(np.diag(wc), y))
    if noise_cov is not None:
        p += noise_cov
    return x, p


class BatchedUKF:
    """UKF over ``dim_x`` states whose predict/update take batched functions."""

    def __init__(self, dim_x: int, alpha: float, beta: float, kappa: float, dim_z: int = 3) -> None:
        self.Wm, self.Wc = merwe_weights(dim_x, alpha, beta, kappa)
        self.x, self.P = np.zeros(dim_x), np.eye(dim_x)
        self.Q, self.R = np.eye(dim_x), np.eye(dim_z)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self.sigmas_f = np.zeros((2 * dim_x + 1, dim_x))
        self.K = np.zeros((dim_x, dim_z))
        self.y, self.z = np.zeros(dim_z), np.array([[None] * dim_z]).T
        self.S, self.SI = np.zeros((dim_z, dim_z)), np.zeros((dim_z, dim_z))
        self._scale = alpha**2 * (dim_x + kappa)  # n + lambda of Merwe's points

    def sigma_points(self) -> np.ndarray:
        """(2n+1, n) sigma points of (x, P); LinAlgError when P is not positive definite."""
        upper = np.linalg.cholesky(self._scale * self.P).T
        return np.vstack((self.x, self.x + upper, self.x - upper))

    def predict_batch(self, fx_batch: BatchFn, q: np.ndarray) -> None:
        """x, P <- UT(fx(X)) + Q, the UKF prediction (Labbe eq. 10.5)."""
        self.sigmas_f = fx_batch(self.sigma_points())
        self.x, self.P = unscented_transform(self.sigmas_f, self.Wm, self.Wc, q)
        self.Q = q
        self.x_prior = self.x.copy()
        self.P_prior = self.P.copy()

    def update_batch(self, z: np.ndarray, r: np.ndarray, hx_batch: BatchFn,
                     gate: float = np.inf) -> bool:
        """Fuse z (m,) with noise r (m, m) through h; False (x, P untouched) when the
        normalised innovation squared y' S^-1 y exceeds ``gate``. Sets y, S, SI, K."""
        sigmas = self.sigma_points()
        sigmas_h = hx_batch(sigmas)
        zp, s = unscented_transform(sigmas_h, self.Wm, self.Wc, r)
        y = z - zp
        si = np.linalg.inv(s)
        self.y, self.S, self.SI, self.z, self.R = y, s, si, z.copy(), r
        if float(y @ si @ y) > gate:
            return False
        pxz = (sigmas - self.x).T @ (self.Wc[:, None] * (sigmas_h - zp))
        self.K = pxz @ si
        self.x = self.x + self.K @ y
        p = self.P - self.K @ s @ self.K.T
        self.P = 0.5 * (p + p.T)
        self.x_post = self.x.copy()
        self.P_post = self.P.copy()
        return True

    def nis(self, rows: slice | None = None) -> float:
        """Normalised innovation squared of the last update, optionally over a sub-block
        of the measurement (e.g. the position rows of a position+velocity update)."""
        if rows is None:
            return float(self.y @ self.SI @ self.y)
        y = self.y[rows]
        return float(y @ np.linalg.solve(self.S[rows, rows], y))

    def set_state(self, x: np.ndarray, p: np.ndarray) -> None:
        self.x = np.array(x, dtype=float)
        self.P = np.array(p, dtype=float)
