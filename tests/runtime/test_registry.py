"""The one table of service command -> Node class agrees with the CLI table, and every
CLI entry names a module that exists."""
from __future__ import annotations

import importlib.util

import pytest

from services.runtime.cli import COMMANDS
from services.runtime.node import Node
from services.runtime.registry import NODE_CLASSES, is_node_command, node_argv, node_class


@pytest.mark.parametrize("command", sorted(NODE_CLASSES))
def test_every_node_command_is_a_cli_command_and_names_its_node_class(command):
    assert command in COMMANDS
    cls = node_class(command)
    assert issubclass(cls, Node) and cls.service == command


def test_every_cli_command_names_a_module_that_exists():
    missing = {name: module for name, (module, _) in COMMANDS.items() if importlib.util.find_spec(module) is None}
    assert missing == {}


def test_tools_run_no_node_and_unknown_commands_say_which_exist():
    assert not is_node_command("router") and is_node_command("mpc")
    with pytest.raises(KeyError, match="node commands"):
        node_class("router")


def test_the_cli_words_before_a_nodes_own_options_are_dropped():
    assert node_argv("mpc", ["run", "--profile", "p.toml"]) == ["--profile", "p.toml"]
    assert node_argv("mpc", ["--profile", "p.toml"]) == ["--profile", "p.toml"]
    assert node_argv("sim", ["run"]) == ["run"]
