"""The contract profile (DESIGN.md §5): the estimator's menu of (delta, epsilon) modes.

The profiler writes it, the VO reads each mode's knob settings from it, the MPC reads
delta / epsilon / sigma / power. File format: TOML, one ``[[modes]]`` table per mode.

Beyond the report's Table I, every mode carries a velocity-error bound and std
(``epsilon_vel_mps``, ``sigma_vel_mps``): the MPC's error set E(eps) lives on the whole
state [p, v]. A profile that did not measure them says how they were chosen in
``assumptions``.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from schemas.toml_io import convert, read_toml

PosFloat = Annotated[float, Meta(gt=0.0)]
NonNegFloat = Annotated[float, Meta(ge=0.0)]
Sigma3 = tuple[NonNegFloat, NonNegFloat, NonNegFloat]


class ProfileError(ValueError):
    """A profile file that cannot be used; the message names the field and value."""


class Knobs(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """VO settings that define a mode (services/vo reads them).

    n_corners: cap #C on detected corners. pyramid_levels: KLT pyramid depth.
    klt_window_px: KLT window side [px]. klt_iterations: max KLT iterations per level.
    refine_iterations: Gauss-Newton refinement iterations of the motion estimate.
    """

    n_corners: Annotated[int, Meta(ge=1)]
    pyramid_levels: Annotated[int, Meta(ge=0, le=8)] = 3
    klt_window_px: Annotated[int, Meta(ge=3, le=101)] = 21
    klt_iterations: Annotated[int, Meta(ge=1, le=100)] = 30
    refine_iterations: Annotated[int, Meta(ge=0, le=100)] = 5


class FusedContract(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, frozen=True):
    """The error of the FUSED state the MPC sees while the estimator flies this mode: the
    estimator's contract after fusion (services/fusion), measured in closed-loop lockstep
    flights of the mode (``contractflight profile fused``). Per axis (n, e, d), e = x_hat - x:

    epsilon_m / epsilon_vel_mps: bounds on |e_p| [m] and |e_v| [m/s] (the largest over the
    profiling flights: a hard bound, as the robust MPC uses it).
    sigma_m / sigma_vel_mps: rms of e_p [m] and e_v [m/s] (the stochastic parts' std).
    increment_m / increment_vel_mps: bounds on the per-frame increment |e_{k+1} - e_k| of
    the position [m] and velocity [m/s] error (the "increment" error model, services/mpc/sets.py).
    steps: MPC steps measured.
    """

    epsilon_m: Sigma3
    epsilon_vel_mps: Sigma3
    sigma_m: Sigma3
    sigma_vel_mps: Sigma3
    increment_m: Sigma3
    increment_vel_mps: Sigma3
    steps: Annotated[int, Meta(ge=1)]


class Mode(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One contract (delta, epsilon) of the error-delay curve.

    delta_s: p90 compute time [s]. epsilon_m: inf-norm over x,y,z of the p90 position
    error [m]. sigma_m: position error std per axis (x, y, z) [m].
    epsilon_vel_mps / sigma_vel_mps: the same for the velocity error [m/s].
    power_w: average estimator power while computing [W]; energy_per_frame_j [J].
    dominated: another mode has both smaller delta and smaller epsilon.
    breach_fraction: share of frames that broke the contract (compute time > delta_s,
    position error > epsilon_m, or LOST) when the mode ran at its own delta [1]
    (profile.assumptions says on which frames; 0 in profiles that did not measure it).
    fused: the fused state's error while this mode flies (FusedContract; None = not
    profiled; the MPC's errors.source = "fused" needs it).
    """

    id: Annotated[int, Meta(ge=0)]
    knobs: Knobs
    delta_s: PosFloat
    epsilon_m: PosFloat
    sigma_m: Sigma3
    epsilon_vel_mps: PosFloat
    sigma_vel_mps: Sigma3
    power_w: NonNegFloat
    energy_per_frame_j: NonNegFloat = 0.0
    dominated: bool = False
    breach_fraction: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0
    fused: FusedContract | None = None


class Measurement(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """How the profile was measured.

    power_source: "measured" (platform power sensor), "cpu_time_x_watts" (CPU time x
    watts_per_core_w), or "published" (taken from a publication).
    """

    machine: str
    dataset: str
    date: str
    power_source: Literal["measured", "cpu_time_x_watts", "published"]
    watts_per_core_w: NonNegFloat = 0.0
    n_frames: Annotated[int, Meta(ge=0)] = 0


class ContractProfile(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A whole profile. frame_period_s: camera period T the modes were profiled for [s].
    fused_measurement: how the modes' ``fused`` contracts were measured (stack, flights, date)."""

    name: str
    frame_period_s: PosFloat
    measurement: Measurement
    modes: list[Mode]
    estimator: str = "vo"
    assumptions: str = ""
    fused_measurement: str = ""
    format_version: Literal[1] = 1

    def mode(self, mode_id: int) -> Mode:
        for mode in self.modes:
            if mode.id == mode_id:
                return mode
        raise KeyError(f"profile {self.name!r} has no mode {mode_id}")

    def usable_modes(self) -> list[Mode]:
        """Modes not marked dominated, in file order."""
        return [m for m in self.modes if not m.dominated]


def validate_profile(profile: ContractProfile) -> ContractProfile:
    """Cross-field checks msgspec cannot express; raise ProfileError naming the field."""
    if not profile.modes:
        raise ProfileError("modes: the profile lists no mode")
    seen: set[int] = set()
    for i, mode in enumerate(profile.modes):
        where = f"modes[{i}]"
        if mode.id in seen:
            raise ProfileError(f"{where}.id: duplicate mode id {mode.id}")
        seen.add(mode.id)
        for name in ("delta_s", "epsilon_m", "epsilon_vel_mps", "power_w"):
            value = getattr(mode, name)
            if not math.isfinite(value):
                raise ProfileError(f"{where}.{name}: must be finite, got {value}")
        if mode.delta_s >= profile.frame_period_s:
            raise ProfileError(
                f"{where}.delta_s: {mode.delta_s} s is not below frame_period_s "
                f"{profile.frame_period_s} s (the estimate would miss the next frame)"
            )
    return profile


def _convert(data: object, origin: str) -> ContractProfile:
    profile = convert(data, ContractProfile, origin, ProfileError)
    try:
        return validate_profile(profile)
    except ProfileError as e:
        raise ProfileError(f"{origin}: {e}") from None


def load_profile(path: str | Path) -> ContractProfile:
    """Read and validate a TOML profile; ProfileError names the file and the field."""
    return _convert(read_toml(path, ProfileError, "profile file"), str(path))


def profile_from_dict(data: dict, origin: str = "<profile>") -> ContractProfile:
    """Validate an already-parsed profile (for tests and generators)."""
    return _convert(data, origin)


def dump_profile(profile: ContractProfile) -> str:
    """TOML text of a validated profile."""
    import tomli_w

    validate_profile(profile)
    data = msgspec.to_builtins(profile)
    for mode in data["modes"]:  # TOML has no null: an unmeasured fused contract is left out
        if mode.get("fused") is None:
            mode.pop("fused", None)
    return tomli_w.dumps(data)


def save_profile(profile: ContractProfile, path: str | Path) -> None:
    """Write a profile as TOML (validated first)."""
    Path(path).write_text(dump_profile(profile))
