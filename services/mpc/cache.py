"""File cache of the offline designs (sets take seconds to compute): one pickle per key,
the key a hash of the profile, the MPC config, the design kind and a format version."""
from __future__ import annotations

import hashlib
import logging
import pickle
from pathlib import Path

import msgspec

from schemas.profile import ContractProfile
from services.mpc.config import MpcConfig
from services.mpc.modesets import Design, Kind, build_design

log = logging.getLogger(__name__)
FORMAT_VERSION = 5


def design_key(profile: ContractProfile, config: MpcConfig, kind: str) -> str:
    """Hex digest over everything the sets depend on (Q and R too: gain ties and the
    classical LQR gain use them; the latency budget L: every model's delay; not alpha)."""
    c = config.cost
    relevant = (config.horizon_steps, config.gravity_mps2, config.volume, config.inputs,
                config.errors, config.gains, (c.q_pos, c.q_vel, c.r_input), config.terminal,
                config.tracking if config.terminal == "tracking" else None,
                config.downstream_latency_s,
                config.sampc if kind == "stochastic" else None)
    blob = msgspec.json.encode([FORMAT_VERSION, kind, profile, relevant])
    return hashlib.sha256(blob).hexdigest()[:24]


def cached_design(profile: ContractProfile, config: MpcConfig, kind: Kind,
                  builder=build_design) -> Design:
    """Load the design from config.cache_dir when present, else build and store it."""
    if not config.cache_dir:
        return builder(profile, config, kind)
    path = Path(config.cache_dir).expanduser() / f"{kind}-{design_key(profile, config, kind)}.pkl"
    if path.exists():
        try:
            with path.open("rb") as f:
                return pickle.load(f)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as e:
            log.warning("ignoring unreadable set cache %s: %s", path, e)
    design = builder(profile, config, kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with tmp.open("wb") as f:
        pickle.dump(design, f)
    tmp.replace(path)
    return design
