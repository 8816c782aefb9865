"""What one flight and one experiment grid are (TOML-able msgspec Structs)."""
from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

Pos = Annotated[float, Meta(gt=0.0)]
NonNeg = Annotated[float, Meta(ge=0.0)]

#: the contract profile each estimator flies with when FlightConfig.profile is "".
PROFILE_FOR_ESTIMATOR = {"injected": "deploy/profiles/paper-odroid-svo.toml",
                         "vo": "deploy/profiles/sim-vo.toml"}


class Setting(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, frozen=True):
    """One controller setting of the grid.

    controller: rampc | sampc | error_aware | fixed_rmpc | classical (services/mpc).
    alpha: weight of estimator power in the cost [1/W]. fixed_mode: for the baselines.
    """

    controller: Literal["rampc", "sampc", "error_aware", "fixed_rmpc", "classical"]
    alpha: NonNeg = 0.0
    fixed_mode: int = 3

    @property
    def label(self) -> str:
        if self.controller in ("fixed_rmpc", "classical"):
            return f"{self.controller} mode {self.fixed_mode}"
        return f"{self.controller} alpha={self.alpha:g}"


class FlightConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One lockstep flight.

    trajectory: reference file (deploy/trajectories/*.toml). seed: sim + estimator noise.
    estimator: "injected" (truth-injected contract estimator, what the report flew) or
    "vo" (the contract VO on the sim's rendered downward camera, lockstep_vo.py).
    takeoff_s: climb to the start of the reference under the take-off law [s];
    settle_s: hover there before the reference starts (not scored) [s].
    extra_s: scored hover after the reference ends [s].
    mpc_config / fusion_config / vehicle_config / profile: files (paths as in deploy/);
    profile "" = the estimator's own (PROFILE_FOR_ESTIMATOR: the paper's Table I for
    "injected", the profile measured for our VO on this machine for "vo").
    time_scale: fly the reference this many times faster (waypoint times / S; scaling.py).
    volume_scale: X shrunk toward its centre by this factor, speed limit too (scaling.py).
    Both 1 = the file's reference in deploy/mpc.toml's X.
    """

    trajectory: str = "deploy/trajectories/hourglass.toml"
    seed: int = 0
    estimator: Literal["injected", "vo"] = "injected"
    takeoff_s: Pos = 3.0
    settle_s: NonNeg = 1.5
    extra_s: NonNeg = 0.5
    mpc_config: str = "deploy/mpc.toml"
    fusion_config: str = "deploy/fusion.toml"
    vehicle_config: str = "deploy/vehicles/hexrotor.toml"
    profile: str = ""
    time_scale: Pos = 1.0
    volume_scale: Annotated[float, Meta(gt=0.0, le=1.0)] = 1.0

    @property
    def profile_path(self) -> str:
        return self.profile or PROFILE_FOR_ESTIMATOR[self.estimator]


def default_grid(alphas: tuple[float, ...] = (0.0, 0.001, 0.01, 0.1, 1.0),
                 modes: tuple[int, ...] = (0, 1, 2, 3)) -> list[Setting]:
    """DESIGN.md §7: both baselines at each fixed mode, RAMPC / SAMPC / error-aware at each alpha."""
    grid = [Setting(controller=c, fixed_mode=m) for c in ("fixed_rmpc", "classical") for m in modes]
    grid += [Setting(controller=c, alpha=a) for c in ("rampc", "sampc", "error_aware") for a in alphas]
    return grid
