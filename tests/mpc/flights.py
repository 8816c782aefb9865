"""Closed-loop reference flights of the controller on the nominal model (shared by the
solver-path equivalence test and tests/bench/bench_mpc.py).

fly_closed_loop steps x_{k+1} = A x_k + B1(delta_k) u_{k-1} + B2(delta_k) u_k of the current
mode (eq. 2) from the trajectory's start, hover, mode 3; exact_reference records the
states of a flight on the exact reference path (OSQP to 1e-8, polished) and replay feeds
those states to another controller.
"""
from __future__ import annotations

from collections.abc import Callable

import msgspec
import numpy as np

from schemas.profile import ContractProfile
from services.mpc.baselines import mode_index
from services.mpc.config import MpcConfig
from services.mpc.controller import ContractController, StepOutput
from services.mpc.modesets import Design
from services.mpc.reference import MinJerkTrajectory

PERIOD_NS = 50_000_000
START_MODE = 3

Step = Callable[[np.ndarray, int, int, int, np.ndarray], StepOutput]


class FlightStep(msgspec.Struct):
    """One step of a recorded flight: the inputs of ContractController.step and what the
    exact path gave (u_0, the next mode)."""

    x: list[float]
    mode: int
    u_prev: list[float]
    u0: list[float]
    next_mode: int


def fly_closed_loop(ctl: ContractController, traj: MinJerkTrajectory, steps: int,
                    step: Step | None = None) -> list[FlightStep]:
    """Fly `steps` frames; step defaults to ctl.step (a timing wrapper may be given)."""
    step = step or ctl.step
    ctl.start_ns, ctl.plan, ctl.selector.last_i = None, None, None
    x, u_prev, mode = np.r_[traj.sample(0.0)[:3], 0, 0, 0], np.zeros(3), START_MODE
    out = []
    for k in range(steps):
        res = step(x, k * PERIOD_NS, k, mode, u_prev)
        if res.u is None:
            raise RuntimeError(f"step {k}: no input ({res.status.flags})")
        out.append(FlightStep(list(x), mode, list(u_prev), list(res.u), res.contract.mode_id))
        m = ctl.design.modes[mode_index(ctl.design, mode)].model
        x = m.a @ x + m.b1 @ u_prev + m.b2 @ res.u
        u_prev, mode = res.u, res.contract.mode_id
    return out


def exact_reference(config: MpcConfig, profile: ContractProfile, design: Design,
                    traj: MinJerkTrajectory, steps: int) -> list[FlightStep]:
    """The flight on the reference path (OSQP), solved to 1e-8 and polished."""
    tight = msgspec.structs.replace(config, solver=msgspec.structs.replace(
        config.solver, backend="osqp", eps_abs=1e-8, eps_rel=1e-8, polish=True,
        max_iter=20000))
    return fly_closed_loop(ContractController(tight, profile, trajectory=traj, design=design),
                           traj, steps)


def replay(ctl: ContractController, flight: list[FlightStep]) -> tuple[float, int, int]:
    """(max |u_0 - u_0,ref|, steps with the same next mode, steps) over the recorded states."""
    ctl.start_ns, ctl.plan, ctl.selector.last_i = None, None, None
    du, same = 0.0, 0
    for k, s in enumerate(flight):
        res = ctl.step(np.array(s.x), k * PERIOD_NS, k, s.mode, np.array(s.u_prev))
        if res.u is None:
            raise RuntimeError(f"step {k}: no input ({res.status.flags})")
        du = max(du, float(np.abs(res.u - np.array(s.u0)).max()))
        same += int(res.contract.mode_id == s.next_mode)
    return du, same, len(flight)
