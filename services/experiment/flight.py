"""One lockstep flight: the sim, the contract estimator, the UKF fusion, the contract MPC
and the bridge's setpoint mapping, composed in one process on the simulated clock.

Timing per frame k (DESIGN.md §1, the report's Fig. 5): the frame is taken at
t_s,k = t0 + kT; the estimate of frame k is released at t_s,k + delta_k (delta_k chosen by
the MPC at step k-1); fusion gives x_hat_k; the MPC computes u_k and the contract for
k+1; u_k is applied at apply_at = t_s,k + delta_k (logical execution time). The MPC's own
computation takes no simulated time (the report lumps it into delta).

Estimators: "injected" (truth at t_s,k with the profiled error, released at exactly
t_s,k + delta_k) or "vo" (the real contract VO on the sim's rendered frame, released at
t_s,k + max(delta_k, its measured compute time); when that is later than apply_at the
setpoint is applied late, at once, and counted: lockstep_vo.py).

Before t0 the vehicle takes off under a PD law on the same estimates (takeoff.py) and
settles in hover at the reference's start: those steps are not scored.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Protocol

import msgspec
import numpy as np

from bridge.config import SetpointConfig
from bridge.setpoint_map import SetpointMapper
from schemas.messages import AttitudeSample, GroundTruth, ImuSample
from schemas.profile import load_profile
from schemas.stack import load_toml_struct
from services.experiment.config import FlightConfig, Setting
from services.experiment.lockstep_vo import LockstepVo, quality_counts
from services.experiment.metrics import FlightScore, estimator_energy, j_true, mode_fractions
from services.experiment.scaling import scaled_volume, time_scaled
from services.experiment.takeoff import takeoff_input, takeoff_target
from services.fusion.config import FusionConfig
from services.fusion.core import FusionCore
from services.mpc.config import MpcConfig
from services.mpc.controller import ContractController
from services.mpc.reference import load_trajectory
from services.sim.simulator import SimOptions, Simulator
from services.sim.vehicle import load_vehicle
from services.vo.injected import InjectedEstimator

log = logging.getLogger(__name__)


@dataclass
class FlightLog:
    """Per scored frame k: time [s], true and estimated state, reference, input, the mode
    frame k was processed in, MPC status fields, whether u_k was applied late."""

    t_s: list[float] = field(default_factory=list)
    x_true: list[np.ndarray] = field(default_factory=list)
    x_hat: list[np.ndarray] = field(default_factory=list)
    x_ref: list[np.ndarray] = field(default_factory=list)
    u: list[np.ndarray] = field(default_factory=list)
    mode: list[int] = field(default_factory=list)
    fallback: list[str] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)
    late: list[bool] = field(default_factory=list)
    tracking_cost: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()}


class FlightObserver(Protocol):
    """Optional hook (e.g. services/vo/sitl_flight.py records a data set): called at each
    frame instant after the sim stepped there, and with each IMU sample handed to fusion.
    With an observer the sim renders its camera; the observer drains the frames, so it
    cannot be combined with the "vo" estimator (which consumes them)."""

    def on_frame_instant(self, sim: Simulator, t_s_ns: int, truth: GroundTruth) -> None: ...

    def on_imu(self, imu: ImuSample) -> None: ...


class Flight:
    """Build once per (setting, flight config); ``run()`` flies and scores it."""

    def __init__(self, setting: Setting, cfg: FlightConfig, mpc_base: MpcConfig | None = None,
                 observer: FlightObserver | None = None) -> None:
        if observer is not None and cfg.estimator == "vo":
            raise ValueError("Flight: an observer drains the camera frames the VO needs; use the injected estimator")
        self.setting, self.cfg, self.observer = setting, cfg, observer
        self.profile = load_profile(cfg.profile_path)
        base = mpc_base or load_toml_struct(cfg.mpc_config, MpcConfig)
        self.mpc_cfg = msgspec.structs.replace(
            base, controller=setting.controller, fixed_mode=setting.fixed_mode,
            initial_mode=setting.fixed_mode if setting.controller in ("fixed_rmpc", "classical") else base.initial_mode,
            cost=msgspec.structs.replace(base.cost, alpha=setting.alpha), trajectory=cfg.trajectory,
            volume=scaled_volume(base.volume, cfg.volume_scale))
        self.trajectory = time_scaled(load_trajectory(cfg.trajectory), cfg.time_scale)
        self.vehicle = load_vehicle(cfg.vehicle_config)
        self.period_ns = int(round(self.profile.frame_period_s * 1e9))
        self.imu_ns = int(round(1e9 / self.vehicle.imu.rate_hz))
        self.controller = ContractController(self.mpc_cfg, self.profile, self.trajectory)
        start = self.trajectory.sample(0.0)[:3]
        ground = (float(start[0]), float(start[1]), 0.0)
        self.sim = Simulator(self.vehicle, SimOptions(
            seed=cfg.seed, camera_enabled=cfg.estimator == "vo" or observer is not None,
            camera_rate_hz=1.0 / self.profile.frame_period_s, start_position_ned_m=ground))
        if cfg.estimator == "vo":
            self.estimator = LockstepVo(self.sim, self.profile, initial_mode=self.mpc_cfg.initial_mode,
                                        initial_position_ned_m=ground)
        else:
            rng = np.random.default_rng(cfg.seed + 1000)
            self.estimator = InjectedEstimator(self.profile, rng, initial_mode=self.mpc_cfg.initial_mode)
        self.fusion = FusionCore(load_toml_struct(cfg.fusion_config, FusionConfig), self.profile)
        lim = self.mpc_cfg.inputs
        self.mapper = SetpointMapper(SetpointConfig(
            hover_thrust=self.vehicle.airframe.hover_thrust(), max_tilt_rad=lim.tilt_max_rad,
            thrust_accel_min_mps2=lim.thrust_accel_min_mps2, thrust_accel_max_mps2=lim.thrust_accel_max_mps2,
            gravity_mps2=self.mpc_cfg.gravity_mps2))
        self.log = FlightLog()

    # -- the loop ------------------------------------------------------------------------
    def run(self) -> FlightScore:
        sim = self.sim
        sim.start_offboard()
        if isinstance(self.estimator, LockstepVo):
            self.estimator.discard_frames()  # seen on the ground before arming
        k0 = -(-sim.now_ns // self.period_ns)  # first frame instant after arming
        n_pre = int(round((self.cfg.takeoff_s + self.cfg.settle_s) * 1e9 / self.period_ns))
        n_fly = int(round((self.trajectory.duration_s + self.cfg.extra_s) * 1e9 / self.period_ns))
        start = self.trajectory.sample(0.0)
        ground = np.r_[start[:2], 0.0]
        u_prev, had_estimate = np.zeros(3), False
        mode_k = self.mpc_cfg.initial_mode
        t0_ns = self.t0_ns = (k0 + n_pre) * self.period_ns
        for k in range(k0, k0 + n_pre + n_fly):
            t_s = k * self.period_ns
            sim.step_to(t_s)
            truth = sim.truth()
            self._take_frame(t_s, truth)
            x_true = np.r_[truth.position_ned_m, truth.velocity_ned_mps]
            delta_ns = int(round(self.profile.mode(mode_k).delta_s * 1e9))
            # released at t_s + max(delta_k, compute): later than delta_k only for the real VO
            self._feed_until(max(t_s + delta_ns, self.estimator.next_release_ns() or 0))
            x_hat = self._estimate_for(k - k0, t_s)
            if t_s < t0_ns:
                target = takeoff_target((t_s - k0 * self.period_ns) * 1e-9, self.cfg.takeoff_s, ground, start[:3])
                had_estimate |= bool(np.all(np.isfinite(x_hat)))
                u = takeoff_input(x_hat, target, had_estimate)
                next_mode = mode_k
            else:
                out = self.controller.step(x_hat, t_s, k, mode_k, u_prev)
                u = out.u if out.u is not None else u_prev
                next_mode = out.contract.mode_id
                self._record(t_s - t0_ns, x_true, x_hat, u, mode_k, out)
            sp = self.mapper.map(float(u[0]), float(u[1]), float(u[2]))
            late_before = sim.late_setpoints
            sim.set_attitude_target_q(sp.q_wxyz, sp.thrust, apply_at_ns=t_s + delta_ns)  # late: at once
            if t_s >= t0_ns:
                self.log.late.append(sim.late_setpoints > late_before)
            self.estimator.request_mode(next_mode, self.estimator.frame_seq)
            u_prev, mode_k = np.array([sp.roll_rad, sp.pitch_rad, sp.thrust_accel_mps2]), next_mode
        return self.score()

    def _take_frame(self, t_s: int, truth: GroundTruth) -> None:
        """Frame instant t_s,k: the estimator samples it (the VO processes the rendered frame)."""
        if self.observer is not None:
            self.observer.on_frame_instant(self.sim, t_s, truth)
        if isinstance(self.estimator, LockstepVo):
            self.estimator.on_frame_instant(t_s, truth.q_wxyz)
        else:
            self.estimator.on_truth(truth)

    def _feed_until(self, t_ns: int) -> None:
        """Advance the sim to t_ns, handing every IMU sample, attitude and range to fusion.
        The sim steps IMU period by IMU period so that each sample goes with the attitude
        at its own stamp (the sim autopilot's attitude estimate is exact): one attitude
        for a whole frame's samples is off by the rotation over up to T (0.03 rad at
        0.7 rad/s, a 0.3 m/s^2 error in the rotated specific force)."""
        sim = self.sim
        while sim.now_ns < t_ns:
            sim.step_to(min(t_ns, (sim.now_ns // self.imu_ns + 1) * self.imu_ns))
            q = sim.state().q_wxyz
            for imu in sim.drain_imu():
                self.fusion.on_attitude(AttitudeSample(stamp_ns=imu.stamp_ns, q_wxyz=q))
                self.fusion.on_imu(imu)
                if self.observer is not None:
                    self.observer.on_imu(imu)
        rng = self.sim.range()
        if rng is not None:
            self.fusion.on_range(rng)

    def _estimate_for(self, frame: int, t_s: int) -> np.ndarray:
        """x_hat_k: the fused state at t_s,k once frame k's estimate is in."""
        latest = None
        for vo in self.estimator.due(self.sim.now_ns):
            for est in self.fusion.on_vo(vo):
                if est.stamp_ns == t_s:
                    latest = est
        if latest is None:
            return np.full(6, np.nan)
        return np.r_[latest.position_ned_m, latest.velocity_ned_mps]

    def _record(self, t_rel_ns: int, x_true, x_hat, u, mode_k: int, out) -> None:
        lg = self.log
        lg.t_s.append(t_rel_ns * 1e-9)
        lg.x_true.append(x_true)
        lg.x_hat.append(x_hat)
        lg.x_ref.append(self.trajectory.sample(t_rel_ns * 1e-9))
        lg.u.append(np.asarray(u, float))
        lg.mode.append(mode_k)
        lg.fallback.append(out.status.fallback)
        lg.solve_ms.append(1e3 * sum(out.status.solve_time_s))
        q = np.r_[self.mpc_cfg.cost.q_pos, self.mpc_cfg.cost.q_vel]
        e = x_true - lg.x_ref[-1]
        lg.tracking_cost.append(float(e @ (q * e)))

    # -- scoring -----------------------------------------------------------------------------
    def score(self) -> FlightScore:
        a = self.log.arrays()
        c = self.mpc_cfg
        q = np.r_[c.cost.q_pos, c.cost.q_vel]
        r = np.asarray(c.cost.r_input)
        modes = self.profile.modes
        pos_err = np.linalg.norm(a["x_true"][:, :3] - a["x_ref"][:, :3], axis=1)
        return FlightScore(
            label=self.setting.label, trajectory=self.trajectory.name or self.cfg.trajectory,
            seed=self.cfg.seed, steps=len(a["t_s"]), duration_s=len(a["t_s"]) * self.profile.frame_period_s,
            j_true=j_true(a["x_true"], a["x_ref"], a["u"], q, r, self.profile.frame_period_s),
            energy_j=estimator_energy(a["mode"], {m.id: m.delta_s for m in modes}, {m.id: m.power_w for m in modes}),
            mode_fraction=mode_fractions(a["mode"], [m.id for m in modes]),
            rms_pos_m=float(np.sqrt(np.mean(pos_err ** 2))), max_pos_m=float(pos_err.max()),
            violations=self._violations(a), fallbacks=int(sum(f != "" for f in a["fallback"])),
            infeasible=int(sum(f in ("shifted", "feedback") for f in a["fallback"])),
            late=int(self.sim.late_setpoints), mean_solve_ms=float(np.mean(a["solve_ms"])),
            estimator=self.cfg.estimator, late_scored=int(np.count_nonzero(a["late"])), **self._vo_score())

    def _vo_score(self) -> dict:
        """The VO's quality flags, deadline misses and compute time over the scored frames."""
        if not isinstance(self.estimator, LockstepVo):
            return {}
        recs = [r for r in self.estimator.records if r.stamp_ns >= self.t0_ns]
        counts = quality_counts(recs)
        compute_ms = np.array([1e3 * r.compute_s for r in recs]) if recs else np.zeros(1)
        return {"vo_degraded": counts["degraded"], "vo_lost": counts["lost"],
                "deadline_missed": counts["deadline_missed"],
                "vo_compute_p50_ms": float(np.median(compute_ms)), "vo_compute_max_ms": float(compute_ms.max())}

    def _violations(self, a: dict[str, np.ndarray]) -> int:
        v, lim = self.mpc_cfg.volume, self.mpc_cfg.inputs
        x, u = a["x_true"], a["u"]
        alt = -x[:, 2]
        out_x = ((x[:, 0] < v.north_min_m) | (x[:, 0] > v.north_max_m) | (x[:, 1] < v.east_min_m)
                 | (x[:, 1] > v.east_max_m) | (alt < v.altitude_min_m) | (alt > v.altitude_max_m)
                 | np.any(np.abs(x[:, 3:]) > v.speed_max_mps, axis=1))
        out_u = np.any(np.abs(u[:, :2]) > lim.tilt_max_rad + 1e-9, axis=1)
        return int(np.count_nonzero(out_x | out_u))


def fly(setting: Setting, cfg: FlightConfig, mpc_base: MpcConfig | None = None) -> tuple[FlightScore, FlightLog]:
    """Fly one setting; returns its score and log."""
    flight = Flight(setting, cfg, mpc_base)
    score = flight.run()
    return score, flight.log
