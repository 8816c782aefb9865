"""Scores of a flight: J_true (the report's eq. (8)) and estimator energy (DESIGN.md §7)."""
from __future__ import annotations

import msgspec
import numpy as np

from schemas.messages import QUALITY_DEGRADED, QUALITY_LOST, VoEstimate
from services.experiment.fused_error import FusedErrorFigures
from services.mpc.config import FlightVolume, InputLimits


class FlightScore(msgspec.Struct, kw_only=True):
    """J_true: time average of (x - x_ref)' Q (x - x_ref) + u' R u on the TRUE state.
    energy_j: sum over frames of power(delta_k) * delta_k [J]. mode_fraction: per mode id.
    rms_pos_m / max_pos_m: true position error [m]. violations: steps with the true state
    outside X or the input outside U. late: setpoints applied after apply_at_ns.
    fallbacks / infeasible: MPC steps that used a fallback / had no feasible mode.
    estimator: "injected" or "vo". Over the scored frames, for the real VO (0 for the
    injected estimator, which always meets its deadline and is never flagged):
    vo_degraded / vo_lost: estimates flagged DEGRADED / LOST (LOST ones are not fused);
    deadline_missed: frames whose compute time exceeded delta_k (each one a setpoint
    applied late: a contract violation); vo_compute_p50_ms / vo_compute_max_ms: the VO's
    measured compute time [ms]; late_scored: setpoints applied late in the scored frames.
    failsafe: the bridge's failsafe reason when it ended the flight early ("" = none;
    steps then counts the frames flown on the reference before it).
    residual_outside / w_hat_outside: the shares of steps whose model residual on the true
    state left W, and whose residual on the MPC's estimate left W_hat (disturbance_check.py:
    Theorem V.1's assumptions; the guarantee is claimed only when both are <= 1 %);
    residual_worst / w_hat_worst: the largest ratio to the set (1 = on its boundary).
    fused: the error of the fused state the MPC saw (fused_error.py; None in older scores)."""

    label: str
    trajectory: str
    seed: int
    steps: int
    duration_s: float
    j_true: float
    energy_j: float
    mode_fraction: dict[int, float]
    rms_pos_m: float
    max_pos_m: float
    violations: int
    fallbacks: int
    infeasible: int
    late: int
    mean_solve_ms: float
    estimator: str = "injected"
    vo_degraded: int = 0
    vo_lost: int = 0
    deadline_missed: int = 0
    late_scored: int = 0
    vo_compute_p50_ms: float = 0.0
    vo_compute_max_ms: float = 0.0
    failsafe: str = ""
    residual_outside: float = 0.0
    w_hat_outside: float = 0.0
    residual_worst: float = 0.0
    w_hat_worst: float = 0.0
    fused: FusedErrorFigures | None = None


#: FlightScore fields measured on the wall clock (MPC solve time, VO compute time): they
#: differ from run to run; everything else of a lockstep flight is reproducible bit for bit
WALL_CLOCK_FIELDS = ("mean_solve_ms", "vo_compute_p50_ms", "vo_compute_max_ms")


def without_wall_clock(score: FlightScore) -> FlightScore:
    """The score with its wall-clock fields zeroed: what two runs of a flight must share."""
    return msgspec.structs.replace(score, **{f: 0.0 for f in WALL_CLOCK_FIELDS})


def j_true(x: np.ndarray, x_ref: np.ndarray, u: np.ndarray, q: np.ndarray, r: np.ndarray,
           period_s: float) -> float:
    """Eq. (8): (1/T_max) sum_k (x_k - x_ref_k)' Q (x_k - x_ref_k) + u_k' R u_k, with
    T_max = steps * h. x, x_ref: (K, 6); u: (K, 3); q: (6,) and r: (3,) diagonals."""
    e = x - x_ref
    stage = np.einsum("ki,i,ki->k", e, q, e) + np.einsum("ki,i,ki->k", u, r, u)
    return float(stage.sum() / (len(stage) * period_s))


def estimator_energy(modes: np.ndarray, delta_s: dict[int, float], power_w: dict[int, float]) -> float:
    """Sum over frames of power(delta_k) * delta_k [J]."""
    return float(sum(power_w[int(m)] * delta_s[int(m)] for m in modes))


def violations(x: np.ndarray, u: np.ndarray, volume: FlightVolume, inputs: InputLimits) -> int:
    """Steps with the true state x (K, 6) outside X or the input u (K, 3) outside U."""
    alt = -x[:, 2]
    out_x = ((x[:, 0] < volume.north_min_m) | (x[:, 0] > volume.north_max_m) | (x[:, 1] < volume.east_min_m)
             | (x[:, 1] > volume.east_max_m) | (alt < volume.altitude_min_m) | (alt > volume.altitude_max_m)
             | np.any(np.abs(x[:, 3:]) > volume.speed_max_mps, axis=1))
    out_u = np.any(np.abs(u[:, :2]) > inputs.tilt_max_rad + 1e-9, axis=1)
    return int(np.count_nonzero(out_x | out_u))


def vo_figures(estimates: list[VoEstimate]) -> dict:
    """The estimator's flags and deadline misses over the scored frames, and its compute
    time [ms] (all 0 for the injected estimator, which is never flagged nor late)."""
    if not estimates or all(e.source != "vo" for e in estimates):
        return {}
    compute_ms = np.array([1e3 * e.compute_time_s for e in estimates])
    return {"vo_degraded": sum(e.quality == QUALITY_DEGRADED for e in estimates),
            "vo_lost": sum(e.quality == QUALITY_LOST for e in estimates),
            "deadline_missed": sum(not e.deadline_met for e in estimates),
            "vo_compute_p50_ms": float(np.median(compute_ms)), "vo_compute_max_ms": float(compute_ms.max())}


def mode_fractions(modes: np.ndarray, mode_ids: list[int]) -> dict[int, float]:
    n = max(len(modes), 1)
    return {m: float(np.count_nonzero(modes == m)) / n for m in mode_ids}
