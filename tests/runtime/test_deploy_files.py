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
