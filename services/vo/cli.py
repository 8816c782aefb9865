"""`contractflight vo`: the contract VO node, or (config estimator = "injected") the
truth-injected contract estimator. See services/vo/node.py."""
from __future__ import annotations

from services.vo.node import main

__all__ = ["main"]
