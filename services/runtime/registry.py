"""The one table of service command -> Node class (lazy import strings, so that looking a
command up loads only its own service). The launcher validates a stack's services with it
and LockstepStack builds its nodes from it; services/runtime/cli.py keeps the table of
every ``contractflight`` subcommand (tools too), whose service entries run these classes."""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from services.runtime.node import Node

#: service command -> "module:Class" of its Node
NODE_CLASSES: dict[str, str] = {
    "sim": "services.sim.node:SimNode",
    "bridge": "bridge.node:BridgeNode",
    "vo": "services.vo.node:VoNode",
    "fusion": "services.fusion.node:FusionNode",
    "mpc": "services.mpc.node:MpcNode",
    "camera": "services.camera.node:CameraNode",
    "mocap": "services.mocap.node:MocapNode",
    "record": "services.recorder.node:RecorderNode",
}

#: CLI words before a node's own options (``contractflight mpc run --config ...``)
CLI_PREFIX: dict[str, tuple[str, ...]] = {"mpc": ("run",)}


def node_argv(command: str, args: list[str]) -> list[str]:
    """A stack entry's ``args`` without the CLI words that select the node (``mpc run``)."""
    prefix = list(CLI_PREFIX.get(command, ()))
    return args[len(prefix):] if args[:len(prefix)] == prefix else args


def is_node_command(command: str) -> bool:
    """True when ``command`` runs a Node (False for tools such as ``router``)."""
    return command in NODE_CLASSES


def node_class(command: str) -> type[Node]:
    """The Node class of a service command; KeyError names the known ones."""
    try:
        module_name, _, class_name = NODE_CLASSES[command].partition(":")
    except KeyError:
        raise KeyError(f"command {command!r} runs no Node; node commands: {sorted(NODE_CLASSES)}") from None
    return getattr(importlib.import_module(module_name), class_name)
