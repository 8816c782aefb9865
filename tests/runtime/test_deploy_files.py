"""The shipped deploy files load: stack files pass the full pre-start check; the Zenoh
configs parse; the compose file names only existing commands."""
from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from schemas.stack import load_stack
from services.runtime.cli import COMMANDS
from services.runtime.service_spec import check_stack

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


@pytest.mark.parametrize("path", sorted((DEPLOY / "stacks").glob("*.toml")), ids=lambda p: p.name)
def test_stack_files_validate_fully(path):
    """What `contractflight up` (and LockstepStack) check before starting anything: names,
    commands, CPUs, each node's args through its own parser and its config file."""
    stack = load_stack(path)
    assert stack.services
    check_stack(stack, path)


@pytest.mark.parametrize("path", sorted((DEPLOY / "zenoh").glob("*.json5")), ids=lambda p: p.name)
def test_zenoh_configs_parse(path):
    zenoh.Config.from_file(str(path))


def test_compose_services_run_known_commands():
    import re

    text = (DEPLOY / "compose.yaml").read_text()
    for cmd in re.findall(r'command: \["([a-z]+)"', text):
        assert cmd in COMMANDS


def _profile_of(svc, stack_path: Path) -> str | None:
    """The contract profile a service flies: its `--profile` argument, else its config file's
    `profile` (vo, fusion) or `profile_path` (mpc); None when it names none."""
    import tomllib

    args = list(svc.args)
    if "--profile" in args:
        return args[args.index("--profile") + 1]
    if not svc.config:
        return None
    cfg = tomllib.loads((stack_path.parent / svc.config).read_text())
    return cfg.get("profile") or cfg.get("profile_path")


STACKS = sorted([*(DEPLOY / "stacks").glob("*.toml"), *(DEPLOY / "stacks" / "fleet").glob("v*.toml"),
                 DEPLOY / "containers" / "stack.toml"])


@pytest.mark.parametrize("path", STACKS, ids=lambda p: p.name)
def test_estimator_fusion_and_mpc_of_a_stack_fly_one_profile(path):
    """The estimator's modes (the anytime VO takes delta as its compute budget), fusion's VO
    noise and the MPC's sets must come from one contract profile: a VO on idle-machine deltas
    under an MPC planning for the paper's truncated and lost track in real time (the
    stale-setpoint failsafe on the firmware-in-the-loop stacks, docs/real-vehicle.md)."""
    stack = load_stack(path)
    profiles = {s.name: p for s in stack.services if s.command in ("vo", "fusion", "mpc")
                and (p := _profile_of(s, path)) is not None}
    assert len(set(profiles.values())) <= 1, profiles
