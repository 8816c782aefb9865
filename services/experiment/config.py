"""What one flight and one experiment grid are (TOML-able msgspec Structs)."""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

Pos = Annotated[float, Meta(gt=0.0)]
NonNeg = Annotated[float, Meta(ge=0.0)]

#: the stack each estimator flies in (``contractflight experiment --estimator``): the
#: truth-injected contract estimator (the paper's Table I profile), or the sim camera ->
#: camera ingest -> contract VO (the profile measured for our VO on this machine)
STACK_FOR_ESTIMATOR = {"injected": "deploy/stacks/lockstep-injected.toml",
                       "vo": "deploy/stacks/lockstep-vo.toml"}


#: the controllers an experiment flies (services/mpc)
ControllerKind = Literal["rampc", "sampc", "error_aware", "latency_aware", "fixed_rmpc", "classical"]


class Setting(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, frozen=True):
    """One controller setting of the grid.

    controller: rampc | sampc | error_aware | latency_aware | fixed_rmpc | classical (services/mpc).
    alpha: weight of estimator power in the cost [1/W]. fixed_mode: for the baselines.
    """

    controller: ControllerKind
    alpha: NonNeg = 0.0
    fixed_mode: int = 3

    @property
    def label(self) -> str:
        if self.controller in ("fixed_rmpc", "classical"):
            return f"{self.controller} mode {self.fixed_mode}"
        return f"{self.controller} alpha={self.alpha:g}"


class FlightConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One lockstep flight of a stack's real nodes (flight.py).

    stack: the stack file (``clock = "lockstep"``, deploy/stacks/lockstep-*.toml): which
    sim, bridge, estimator, fusion and MPC services fly, with their configs.
    trajectory: reference file (deploy/trajectories/*.toml). seed: every service whose
    config has a ``seed`` (sim noise, injected errors) gets this one.
    takeoff_s: the MPC node's climb to the start of the reference (its ``takeoff``
    command) [s]; settle_s: hover there before ``start`` (not scored) [s].
    extra_s: scored hover after the reference ends [s].
    time_scale: fly the reference this many times faster (waypoint times / S; scaling.py).
    volume_scale: X shrunk toward its centre by this factor, speed limit too (scaling.py).
    Both 1 = the file's reference in the stack's MPC config's X.
    mpc_terminal: override the MPC config's ``terminal`` ("" = the stack's; "none" = no
    terminal set, for the study with and without the robust Z_f; "tracking" = the invariant
    set with an artificial steady state, services/mpc/tracking_set.py).
    attitude_lag_scale: the sim's attitude loop made this many times slower (its
    attitude_p_per_s divided by it: the lag the MPC's hover model does not have; 1 = the
    vehicle file's, ~0.15 s).
    mpc_process_accel_mps2: override the MPC config's W (errors.process_accel_mps2 [m/s^2], the
    bound on the model's acceleration residual; 0 = the stack's): W sized from measured residuals.
    mpc_error_source: override the MPC config's errors.source ("" = the stack's; "estimator" =
    the estimator's contract; "fused" = the fused state's profiled contract).
    """

    stack: str = STACK_FOR_ESTIMATOR["injected"]
    trajectory: str = "deploy/trajectories/hourglass.toml"
    seed: int = 0
    takeoff_s: Pos = 3.0
    settle_s: NonNeg = 1.5
    extra_s: NonNeg = 0.5
    time_scale: Pos = 1.0
    volume_scale: Annotated[float, Meta(gt=0.0, le=1.0)] = 1.0
    mpc_terminal: Literal["", "invariant", "tracking", "none"] = ""
    attitude_lag_scale: Pos = 1.0
    mpc_process_accel_mps2: NonNeg = 0.0
    mpc_error_source: Literal["", "estimator", "fused"] = ""


#: the controllers that choose the mode (the rest fly one fixed mode)
SELECTION_RULES: tuple[ControllerKind, ...] = ("rampc", "sampc", "error_aware", "latency_aware")


def default_grid(alphas: tuple[float, ...] = (0.0, 0.001, 0.01, 0.1, 1.0),
                 modes: tuple[int, ...] = (0, 1, 2, 3)) -> list[Setting]:
    """DESIGN.md §7: both baselines at each fixed mode, the selection rules at each alpha."""
    grid = [Setting(controller=c, fixed_mode=m) for c in ("fixed_rmpc", "classical") for m in modes]
    grid += [Setting(controller=c, alpha=a) for c in SELECTION_RULES for a in alphas]
    return grid
