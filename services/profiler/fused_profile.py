"""A mode's FusedContract (schemas/profile.py) from the fused-error figures of flights that
flew only that mode (services/experiment/fused_error.py): per axis, the bounds are the
largest error and increment seen times ``margin`` (a finite sample's maximum is below the
supremum it stands for), the stds the rms over all the flights' steps."""
from __future__ import annotations

from collections.abc import Sequence

import msgspec
import numpy as np

from schemas.frames import vec3
from schemas.profile import ContractProfile, FusedContract
from services.experiment.fused_error import FusedErrorFigures

#: default factor on the largest observed error and increment [1]
DEFAULT_MARGIN = 1.2


def fused_contract(figures: Sequence[FusedErrorFigures], margin: float = DEFAULT_MARGIN) -> FusedContract:
    """The module doc's contract over the flights' figures (at least one step in all)."""
    steps = sum(f.steps for f in figures)
    if steps == 0:
        raise ValueError("no flight measured a finite fused estimate: nothing to profile")
    peak = lambda name: margin * np.max([getattr(f, name) for f in figures], axis=0)  # noqa: E731
    rms = lambda name: np.sqrt(np.sum([getattr(f, name) for f in figures], axis=0) / steps)  # noqa: E731
    return FusedContract(
        epsilon_m=vec3(peak("pos_max_m")), epsilon_vel_mps=vec3(peak("vel_max_mps")),
        sigma_m=vec3(rms("pos_sq_sum_m2")), sigma_vel_mps=vec3(rms("vel_sq_sum_m2ps2")),
        increment_m=vec3(peak("pos_increment_max_m")), increment_vel_mps=vec3(peak("vel_increment_max_mps")),
        steps=steps)


def with_fused(profile: ContractProfile, contracts: dict[int, FusedContract], measurement: str) -> ContractProfile:
    """The profile with these modes' fused contracts (the others keep theirs) and how they
    were measured."""
    unknown = set(contracts) - {m.id for m in profile.modes}
    if unknown:
        raise KeyError(f"profile {profile.name!r} has no mode {sorted(unknown)}")
    modes = [msgspec.structs.replace(m, fused=contracts.get(m.id, m.fused)) for m in profile.modes]
    return msgspec.structs.replace(profile, modes=modes, fused_measurement=measurement)
