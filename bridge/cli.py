"""`contractflight bridge`: the MAVLink bridge node (bridge/node.py; docs/bridge.md).

    contractflight bridge --config deploy/bridge.toml --url udpin:0.0.0.0:14540      # PX4 SITL
    contractflight bridge --config deploy/bridge.toml --url tcp:127.0.0.1:5760       # ArduPilot SITL
    contractflight bridge --url /dev/ttyACM0:921600 --signing-key-file key.hex       # hardware
"""
from __future__ import annotations

from bridge.node import BridgeNode
from services.runtime.node import run_node


def main(argv: list[str]) -> int:
    return run_node(BridgeNode, argv)
