"""Configuration of the contract MPC (deploy/mpc.toml): flight volume, input limits,
disturbance and error models, cost weights, solver settings. Units in every field name."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from schemas.stack import load_toml_struct

Pos = Annotated[float, Meta(gt=0.0)]
NonNeg = Annotated[float, Meta(ge=0.0)]
Vec3 = tuple[float, float, float]


class FlightVolume(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """State constraint set X (a box in NED). Altitude = -z, so z in [-alt_max, -alt_min]."""

    north_min_m: float = -2.5
    north_max_m: float = 2.5
    east_min_m: float = -2.5
    east_max_m: float = 2.5
    altitude_min_m: NonNeg = 0.2
    altitude_max_m: Pos = 2.5
    speed_max_mps: Pos = 2.0  # per axis (the box |v_i| <= speed_max)


class InputLimits(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Input constraint set U: |roll|, |pitch| <= tilt_max_rad; thrust_accel within limits."""

    tilt_max_rad: Pos = 0.5235987755982988  # 30 deg
    thrust_accel_min_mps2: float = -4.0
    thrust_accel_max_mps2: float = 4.0


class ErrorModel(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """How the estimation error enters the disturbance w_hat = w + A e_k - e_{k+1} (eq. 9).

    kind = "independent": the report's set W_hat = W + A E(eps_k) + (-E(eps)), errors
    independent worst cases every frame. kind = "increment" (ours): the error changes by
    at most a bounded increment per frame, |e_{k+1} - e_k|_i <= f_i * max(eps_k, eps)_i
    + (eps_k - eps)_i^+, so W_hat = W + (A - I) E(eps_k) + (-D); f = pos/vel fractions.
    process_accel_mps2: bound on the continuous acceleration disturbance w_c per axis.
    source: whose error E(eps) bounds. "estimator": the mode's own contract (epsilon_m,
    epsilon_vel_mps, sigma_*; the report's choice); "fused": the error of the fused state the
    MPC actually sees while that mode flies (the mode's profiled FusedContract: per-axis
    bounds and stds, and the measured per-frame increments instead of the fractions above).
    """

    kind: Literal["independent", "increment"] = "increment"
    source: Literal["estimator", "fused"] = "estimator"
    pos_increment_fraction: NonNeg = 0.1
    vel_increment_fraction: NonNeg = 0.05
    process_accel_mps2: NonNeg = 0.2


def with_error_source(errors: ErrorModel, source: str | None) -> ErrorModel:
    """The error model with its source replaced (a node's --error-source), unchanged for None / ""."""
    if not source:
        return errors
    if source not in ("estimator", "fused"):
        raise ValueError(f"errors.source: {source!r} is neither 'estimator' nor 'fused'")
    return msgspec.structs.replace(errors, source=source)


class CostWeights(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Stage cost (x - x_ref)' Q (x - x_ref) + u' R u (diagonal) + alpha * power [W].
    q_pos [1/m^2], q_vel [s^2/m^2], r_input [1/rad^2, 1/rad^2, s^4/m^2]; deploy/mpc.toml says
    why R on tilt is 4 (the attitude loop's lag)."""

    q_pos: Vec3 = (4.0, 4.0, 4.0)
    q_vel: Vec3 = (1.0, 1.0, 1.0)
    r_input: Vec3 = (4.0, 4.0, 0.05)
    alpha: NonNeg = 0.0


class GainSearch(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Candidate gains K(delta) (eq. 14-15): closed-loop poles (0, r_fast, r_slow) per axis,
    chosen on a grid to keep the tightening of eq. (13) small (the report's nilpotent remark)."""

    pole_grid: list[float] = msgspec.field(
        default_factory=lambda: [0.0, 0.2, 0.4, 0.55, 0.7, 0.8, 0.85, 0.9, 0.93, 0.96])


class SampcConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Chance constraints (Sec. VI / XI): risk zeta split evenly over the rows of Z."""

    zeta: Annotated[float, Meta(gt=0.0, le=1.0)] = 0.05
    bound: Literal["chebyshev", "hoeffding", "bernstein"] = "hoeffding"


class TrackingConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """terminal = "tracking" (services/mpc/tracking_set.py). steady_state_fraction: lambda, the
    share of Z_N's position range (about its centre) the artificial steady state p_s may take
    (< 1: the invariant set is then finitely determined). offset_weight_per_m2: the QP's cost
    on (p_s - r_N)^2 per axis [1/m^2] (keeps the QP strictly convex; not a feasibility matter)."""

    steady_state_fraction: Annotated[float, Meta(gt=0.0, lt=1.0)] = 0.98
    offset_weight_per_m2: Pos = 0.1


class SolverConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Which QP path solves eq. (12), and the OSQP settings (polish off, eps ~1e-4, warm start).

    backend: "daqp" (default): the QP condensed per axis (12 QPs of N + 1 variables for 4
    modes, services/mpc/axis_qp.py) on DAQP, a dual active-set solver, exact to 1e-6.
    "osqp": the reference path, the full sparse QP per mode on OSQP (services/mpc/qp.py).
    "osqp_axis", "proxsuite", "piqp": the condensed QPs on those solvers (benchmarks;
    proxsuite and piqp are not project dependencies). BENCHMARKS.md compares them.

    check_termination: residuals checked every this many ADMM iterations.
    adaptive_rho_interval: rho re-estimated every this many iterations (a fixed count;
    0, OSQP's time-based choice, would make the iteration count depend on the load).
    scaling: Ruiz equilibration passes at setup. Sweep on the spiral and hourglass
    (docs/mpc.md): these defaults are within the noise of the best setting.
    """

    backend: Literal["daqp", "osqp", "osqp_axis", "proxsuite", "piqp"] = "daqp"
    eps_abs: Pos = 1e-4
    eps_rel: Pos = 1e-4
    max_iter: Annotated[int, Meta(ge=10)] = 4000
    check_termination: Annotated[int, Meta(ge=1)] = 5
    adaptive_rho_interval: Annotated[int, Meta(ge=1)] = 50
    scaling: Annotated[int, Meta(ge=0)] = 10
    rho: Pos = 0.1
    polish: bool = False


class MpcConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """The whole MPC config.

    horizon_steps: N (the QP has inputs u_0..u_N, states x_1..x_{N+1}).
    controller: "rampc", "sampc", "error_aware", "fixed_rmpc", "classical", "latency_aware".
    fixed_mode: the mode of the two baselines. initial_mode: (delta_0, eps_0).
    profile_path: contract profile (relative to the working directory).
    cache_dir: where the offline sets are cached ("" disables the cache).
    hover_thrust_frac: not used by the MPC; the bridge maps thrust_accel with it.
    error_aware_weight: scale of the expected error cost added per mode (error_aware).
    latency_noise_rms_mps2: rms of the acceleration disturbance per axis (n, e, d) [m/s^2]
    whose covariance Sigma_w the latency-aware rule prices (services/mpc/selection.py);
    (0, 0, 0) = W's uniform std (errors.process_accel_mps2 / sqrt 3). Sized from the model
    residuals measured in flight (docs/mpc.md).
    downstream_latency_s: the latency budget L [s] from the estimate's release (t_s + delta)
    to the setpoint in force at the autopilot: fusion, MPC, three bus hops, the bridge's LET
    scheduler (measured by tests/bench/bench_e2e.py). Every mode's plant delay is delta_i + L:
    apply_at = t_s + delta_i + L and the prediction model is discretised at delta_i + L
    (services/mpc/latency.py, DESIGN.md §1); delta_i + L must stay below the frame period.
    terminal: the robust designs' terminal constraint: "invariant" = Z_f of eq. (16)-(17) (the
    maximal RPI set around the hover point; Theorem V.1's recursive feasibility), "none" = only
    (x_{N+1}, u_N) in the pair's Z_N box (no invariance, no guarantee: the comparison of issue 13),
    "tracking" = an invariant set over the state and an artificial steady state the QP chooses
    (services/mpc/tracking_set.py: any hover point of the tightened volume; recursive
    feasibility kept).
    """

    profile_path: str = "deploy/profiles/paper-odroid-svo.toml"
    horizon_steps: Annotated[int, Meta(ge=2, le=60)] = 15
    controller: Literal["rampc", "sampc", "error_aware", "fixed_rmpc", "classical", "latency_aware"] = "rampc"
    fixed_mode: Annotated[int, Meta(ge=0)] = 3
    initial_mode: Annotated[int, Meta(ge=0)] = 3
    trajectory: str = "deploy/trajectories/hourglass.toml"
    gravity_mps2: Pos = 9.81
    cache_dir: str = "~/.cache/contractflight/mpc"
    error_aware_weight: NonNeg = 1.0
    latency_noise_rms_mps2: tuple[NonNeg, NonNeg, NonNeg] = (0.0, 0.0, 0.0)
    terminal: Literal["invariant", "tracking", "none"] = "invariant"
    tracking: TrackingConfig = msgspec.field(default_factory=TrackingConfig)
    downstream_latency_s: Annotated[float, Meta(ge=0.0, lt=0.05)] = 0.005
    volume: FlightVolume = msgspec.field(default_factory=FlightVolume)
    inputs: InputLimits = msgspec.field(default_factory=InputLimits)
    errors: ErrorModel = msgspec.field(default_factory=ErrorModel)
    cost: CostWeights = msgspec.field(default_factory=CostWeights)
    gains: GainSearch = msgspec.field(default_factory=GainSearch)
    sampc: SampcConfig = msgspec.field(default_factory=SampcConfig)
    solver: SolverConfig = msgspec.field(default_factory=SolverConfig)


def load_mpc_config(path: str | Path) -> MpcConfig:
    """Read deploy/mpc.toml (or another file); errors name the file and field."""
    return load_toml_struct(path, MpcConfig)
