"""The shipped deploy files load: stack files validate and name real commands; the Zenoh
configs parse; the compose file names only existing commands."""
from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from schemas.stack import load_stack
from services.runtime.cli import COMMANDS

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"


@pytest.mark.parametrize("path", sorted((DEPLOY / "stacks").glob("*.toml")), ids=lambda p: p.name)
def test_stack_files_validate_and_use_known_commands(path):
    stack = load_stack(path)
    assert stack.services
    for spec in stack.services:
        assert spec.command in COMMANDS, f"{path.name}: {spec.name} runs unknown command {spec.command}"


@pytest.mark.parametrize("path", sorted((DEPLOY / "zenoh").glob("*.json5")), ids=lambda p: p.name)
def test_zenoh_configs_parse(path):
    zenoh.Config.from_file(str(path))


def test_compose_services_run_known_commands():
    import re

    text = (DEPLOY / "compose.yaml").read_text()
    for cmd in re.findall(r'command: \["([a-z]+)"', text):
        assert cmd in COMMANDS
