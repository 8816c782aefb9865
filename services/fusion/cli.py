"""`contractflight fusion`: run the UKF fusion node (see services/fusion/node.py).

Examples:
  contractflight fusion --config deploy/fusion.toml
  contractflight fusion --stack deploy/stack.toml --profile deploy/profiles/paper-odroid-svo.toml
"""
from __future__ import annotations

from services.fusion.node import FusionNode
from services.runtime.node import run_node


def main(argv: list[str]) -> int:
    return run_node(FusionNode, argv, prog="contractflight fusion")
