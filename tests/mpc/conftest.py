"""Shared fixtures: the paper profile, the MPC config (sets cached in a session tmp dir)."""
from __future__ import annotations

import msgspec
import pytest

from schemas.profile import load_profile
from services.mpc.config import load_mpc_config
from services.mpc.controller import load_design

PROFILE = "deploy/profiles/paper-odroid-svo.toml"


@pytest.fixture(scope="session")
def profile():
    return load_profile(PROFILE)


@pytest.fixture(scope="session")
def config(tmp_path_factory):
    cfg = load_mpc_config("deploy/mpc.toml")
    return msgspec.structs.replace(cfg, cache_dir=str(tmp_path_factory.mktemp("mpc-cache")))


@pytest.fixture(scope="session")
def robust(profile, config):
    return load_design(profile, config, "robust")


@pytest.fixture(scope="session")
def stochastic(profile, config):
    return load_design(profile, config, "stochastic")



def _with_terminal(config, terminal: str):
    return msgspec.structs.replace(config, terminal=terminal)


@pytest.fixture(scope="session")
def tracking(profile, config):
    """The robust design with the tracking terminal set (services/mpc/tracking_set.py)."""
    return load_design(profile, _with_terminal(config, "tracking"), "robust")


@pytest.fixture(scope="session")
def tracking_config(config):
    return _with_terminal(config, "tracking")


@pytest.fixture(scope="session")
def invariant(profile, config):
    """The robust design with the report's Z_f around the hover point (eq. 16-17)."""
    return load_design(profile, _with_terminal(config, "invariant"), "robust")


@pytest.fixture(scope="session")
def estimator_config(config):
    """deploy/mpc.toml on the estimator's own contracts (errors.source = "estimator") and the
    old W of 0.2 m/s^2: the paper profile's modes then differ in accuracy (mode 3 the most
    accurate, with the largest sets), which the mode-choice tests are about."""
    return msgspec.structs.replace(config, errors=msgspec.structs.replace(
        config.errors, source="estimator", process_accel_mps2=0.2))


@pytest.fixture(scope="session")
def estimator_robust(profile, estimator_config):
    return load_design(profile, estimator_config, "robust")
