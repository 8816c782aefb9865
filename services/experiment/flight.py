"""One lockstep flight of a stack's real nodes (DESIGN.md §7): the stack file (e.g.
deploy/stacks/lockstep-injected.toml: sim, bridge, estimator, fusion, MPC) runs in one
process on the in-process bus (services/runtime/lockstep.py), with this setting's MPC
config; the flight only drives it like an operator and scores what it taps.

Operator sequence: once fcu/status says the autopilot is connected, ``offboard`` and
``arm`` to the bridge; ``takeoff`` to the MPC node (it climbs to the reference's start in
takeoff_s, services/mpc/phases.py); settle_s of hover; ``start`` to the MPC node (the
reference clock t0 = the first frame stamped at or after it); then the scored frames: the
first (reference duration + extra_s) / T frames flown on the reference, or those flown
until the bridge fails safe (e.g. a VO that lost track for longer than the bridge's
stale-setpoint time: the score then names the failsafe). The timing per frame is the
stack's own: frame at t_s,k, estimate released by the estimator service, fusion, MPC, and
the bridge's LET scheduler sending SET_ATTITUDE_TARGET at apply_at = t_s,k + delta_k + L to
the sim's autopilot over MAVLink.
"""
from __future__ import annotations

import logging
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import tomli_w

from schemas.profile import ContractProfile, load_profile
from schemas.stack import load_stack
from services.experiment.config import FlightConfig, Setting
from services.experiment.disturbance_check import DisturbanceFractions, fractions
from services.experiment.fused_error import fused_error_figures
from services.experiment.metrics import FlightScore, estimator_energy, j_true, mode_fractions, violations, vo_figures
from services.experiment.recorder import FlightLog, FlightRecorder
from services.experiment.scaling import scaled_volume, time_scaled
from services.mpc.config import ErrorModel, MpcConfig, with_error_source
from services.mpc.controller import load_design
from services.mpc.reference import MinJerkTrajectory, load_trajectory
from services.runtime.lockstep import LockstepStack
from services.runtime.registry import is_node_command
from services.runtime.service_spec import resolve_service

log = logging.getLogger(__name__)

#: stack time an operator command may take to be answered (PX4's offboard entry streams 1.2 s first) [s]
COMMAND_TIMEOUT_S = 5.0
Tap = tuple[Any, Callable[[Any], None]]


def service_setup(stack_path: str, name: str) -> tuple[Any, Any]:
    """(config, parsed args) the stack file gives service ``name``, as its node would get them."""
    return (r := resolve_service(load_stack(stack_path).service(name), Path(stack_path))).config, r.args


def stack_profile(stack_path: str) -> ContractProfile:
    """The contract profile the stack's MPC flies with (its --profile, else its config's)."""
    config, args = service_setup(stack_path, "mpc")
    return load_profile(getattr(args, "profile", None) or config.profile_path)


def trajectory_file(trajectory: MinJerkTrajectory, directory: Path) -> str:
    """The (time-scaled) reference as a trajectory file for the MPC node's config: the
    waypoints with their velocities, so the node rebuilds exactly these quintics."""
    path = directory / f"{trajectory.name or 'reference'}.toml"
    wps = [{"t_s": float(t), "position_ned_m": [float(v) for v in p], "velocity_ned_mps": [float(v) for v in vel]}
           for t, p, vel in zip(trajectory.times, trajectory.positions, trajectory.velocities, strict=True)]
    path.write_text(tomli_w.dumps({"name": trajectory.name or "reference", "waypoints": wps}))
    return str(path)


class Flight:
    """Build once per (setting, flight config); ``run()`` flies and scores it. ``taps``:
    extra (topic, callback) observers of the bus (e.g. the profiler's recorder)."""

    def __init__(self, setting: Setting, cfg: FlightConfig, taps: list[Tap] | None = None) -> None:
        self.setting, self.cfg, self.taps = setting, cfg, list(taps or [])
        self._dir = tempfile.TemporaryDirectory(prefix="cf-flight-")
        self.trajectory = time_scaled(load_trajectory(cfg.trajectory), cfg.time_scale)
        base, mpc_args = service_setup(cfg.stack, "mpc")
        traj = cfg.trajectory if cfg.time_scale == 1.0 else trajectory_file(self.trajectory, Path(self._dir.name))
        self.mpc_cfg: MpcConfig = msgspec.structs.replace(
            base, controller=setting.controller, fixed_mode=setting.fixed_mode,
            initial_mode=setting.fixed_mode if setting.controller in ("fixed_rmpc", "classical") else base.initial_mode,
            cost=msgspec.structs.replace(base.cost, alpha=setting.alpha), trajectory=traj,
            volume=scaled_volume(base.volume, cfg.volume_scale),
            profile_path=getattr(mpc_args, "profile", None) or base.profile_path,
            terminal=cfg.mpc_terminal or base.terminal,
            errors=msgspec.structs.replace(_error_model(base.errors, mpc_args, cfg), process_accel_mps2=
                                           cfg.mpc_process_accel_mps2 or base.errors.process_accel_mps2))
        self.profile = load_profile(self.mpc_cfg.profile_path)
        self.configs = {**_seeded(cfg.stack, cfg.seed), "mpc": self.mpc_cfg}
        if cfg.attitude_lag_scale != 1.0:
            self.configs["sim"] = _slower_attitude(self.configs.get("sim") or service_setup(cfg.stack, "sim")[0],
                                                   cfg.attitude_lag_scale, Path(self._dir.name))
        self.recorder = FlightRecorder()
        self.log = FlightLog()
        self.t0_ns: int | None = None
        self.sim_seconds = 0.0   # stack time the flight took, from start to close [s]

    # -- flying --------------------------------------------------------------------------
    def run(self) -> FlightScore:
        stack = LockstepStack.from_file(self.cfg.stack, configs=self.configs)
        self.recorder.attach(stack.tap)
        for what, cb in self.taps:
            stack.tap(what, cb)
        stack.start()
        try:
            self._fly(stack)
            self.sim_seconds = stack.now_ns() * 1e-9
        finally:
            stack.close()
            self._dir.cleanup()
        return self.score()

    def _fly(self, stack: LockstepStack) -> None:
        period_s = self.profile.frame_period_s
        fcu = self.recorder.fcu
        if not stack.run_for(COMMAND_TIMEOUT_S, stop=lambda: bool(fcu) and fcu[-1].connected):
            raise RuntimeError(f"the bridge found no autopilot in {COMMAND_TIMEOUT_S} s of stack time")
        self._command(stack, "bridge", "offboard")
        self._command(stack, "bridge", "arm")
        self._command(stack, "mpc", "takeoff", value=self.cfg.takeoff_s)
        stack.run_for(self.cfg.takeoff_s + self.cfg.settle_s)
        self._command(stack, "mpc", "start")
        n = self.n_scored
        delta_max_s = max(m.delta_s for m in self.profile.modes) + self.mpc_cfg.downstream_latency_s  # tau = delta + L
        rec = self.recorder
        stack.run_for((n + 1) * period_s + delta_max_s + period_s,
                      stop=lambda: rec.reference_frames >= n or bool(rec.failsafe()))
        if rec.failsafe():
            log.warning("%s: the bridge failed safe (%s) after %d of %d scored frames", self.setting.label,
                        rec.failsafe(), rec.reference_frames, n)
        # the last scored frame's setpoint still acts until apply_at: run to it
        stack.run_for(delta_max_s)

    @staticmethod
    def _command(stack: LockstepStack, service: str, verb: str, value: float = 0.0) -> None:
        reply = stack.command(service, verb, value=value, timeout_s=COMMAND_TIMEOUT_S)
        if reply is None or not reply.ok:
            raise RuntimeError(f"{service} {verb}: {reply.message if reply else 'no reply'}")
        log.debug("%s %s: %s", service, verb, reply.message)

    @property
    def n_scored(self) -> int:
        return int(round((self.trajectory.duration_s + self.cfg.extra_s) / self.profile.frame_period_s))

    # -- scoring ---------------------------------------------------------------------------
    def score(self) -> FlightScore:
        c, rec = self.mpc_cfg, self.recorder
        q = np.r_[c.cost.q_pos, c.cost.q_vel]
        self.log = lg = rec.scored(self.n_scored, self.trajectory, q)
        self.t0_ns = t0 = rec.reference_start_ns() or 0
        a = lg.arrays()
        modes, period_s = self.profile.modes, self.profile.frame_period_s
        pos_err = np.linalg.norm(a["x_true"][:, :3] - a["x_ref"][:, :3], axis=1)
        late, late_scored = rec.late_since(t0)
        vo = rec.vo_since(t0)
        dist = self._disturbances(a)
        return FlightScore(
            label=self.setting.label, trajectory=self.trajectory.name or self.cfg.trajectory,
            seed=self.cfg.seed, steps=len(a["t_s"]), duration_s=len(a["t_s"]) * period_s,
            j_true=j_true(a["x_true"], a["x_ref"], a["u"], q, np.asarray(c.cost.r_input), period_s),
            energy_j=estimator_energy(a["mode"], {m.id: m.delta_s for m in modes}, {m.id: m.power_w for m in modes}),
            mode_fraction=mode_fractions(a["mode"], [m.id for m in modes]),
            rms_pos_m=float(np.sqrt(np.mean(pos_err ** 2))), max_pos_m=float(pos_err.max()),
            violations=violations(a["x_true"], a["u"], c.volume, c.inputs),
            fallbacks=int(sum(f != "" for f in a["fallback"])),
            infeasible=int(sum(f in ("shifted", "feedback") for f in a["fallback"])),
            late=late, mean_solve_ms=float(np.mean(a["solve_ms"])),
            estimator=vo[0].source if vo else "", late_scored=late_scored, failsafe=rec.failsafe(),
            residual_outside=dist.residual_outside, w_hat_outside=dist.w_hat_outside,
            residual_worst=dist.residual_worst, w_hat_worst=dist.w_hat_worst,
            fused=fused_error_figures(a["x_true"], a["x_hat"]), **vo_figures(vo))

    def _disturbances(self, a: dict[str, np.ndarray]) -> DisturbanceFractions:
        """The shares of steps outside W and W_hat (disturbance_check.py), on the robust design's
        models (the classical baseline's zero-delay model is not the plant)."""
        design = load_design(self.profile, self.mpc_cfg, "robust")
        return fractions(a["x_true"], a["x_hat"], a["u"], a["mode"], design, self.mpc_cfg,
                         self.profile.usable_modes())


def _error_model(errors: ErrorModel, mpc_args: Any, cfg: FlightConfig) -> ErrorModel:
    """The error model the stack's MPC node flies (its --error-source over its config's), and
    the flight's mpc_error_source unless the stack fixes another one (a clear error then:
    the node would fly the stack's)."""
    fixed = getattr(mpc_args, "error_source", None)
    if fixed and cfg.mpc_error_source and cfg.mpc_error_source != fixed:
        raise ValueError(f"{cfg.stack}: its mpc service fixes --error-source {fixed}; "
                         f"mpc_error_source {cfg.mpc_error_source!r} cannot fly it")
    return with_error_source(errors, fixed or cfg.mpc_error_source)


def _seeded(stack_path: str, seed: int) -> dict[str, Any]:
    """Config overrides giving every service of the stack whose config has a ``seed`` field
    (the sim's noise, the injected estimator's errors) the flight's seed."""
    out = {}
    for spec in load_stack(stack_path).services:
        if spec.enabled and is_node_command(spec.command):
            config, _ = service_setup(stack_path, spec.name)
            if "seed" in getattr(config, "__struct_fields__", ()):
                out[spec.name] = msgspec.structs.replace(config, seed=seed)
    return out


def _slower_attitude(sim_cfg: Any, scale: float, directory: Path) -> Any:
    """The sim's config flying a copy of its vehicle file whose attitude loop is `scale` times
    slower (attitude_p_per_s / scale: the first-order attitude lag's time constant x scale)."""
    from services.sim.vehicle import DEFAULT_VEHICLE_FILE
    src = Path(sim_cfg.vehicle_file or DEFAULT_VEHICLE_FILE)
    vehicle = tomllib.loads(src.read_text())
    vehicle["attitude"]["attitude_p_per_s"] = [p / scale for p in vehicle["attitude"]["attitude_p_per_s"]]
    path = directory / f"vehicle-lag-{scale:g}.toml"
    path.write_text(tomli_w.dumps(vehicle))
    return msgspec.structs.replace(sim_cfg, vehicle_file=str(path))


def quiet_nodes() -> None:
    """The nodes' own INFO lines (discovery, mode changes, fusion counts) at WARNING: in a
    grid of flights the progress lines are the output."""
    for name in ("cf", "bridge", "services.sim", "services.runtime", "services.vo", "services.camera"):
        logging.getLogger(name).setLevel(logging.WARNING)


def fly(setting: Setting, cfg: FlightConfig) -> tuple[FlightScore, FlightLog]:
    """Fly one setting; returns its score and log."""
    flight = Flight(setting, cfg)
    score = flight.run()
    return score, flight.log
