"""Mode gate: the MPC does not choose a mode the VO's contract monitor reports as
breaking its contract (ContractViolation, services/vo/contract_monitor.py) until the
monitor clears it. Pure core: applied to the controller's StepOutput by the MPC node."""
from __future__ import annotations

import logging
import math

import msgspec

from schemas.messages import ContractViolation
from schemas.profile import ContractProfile

log = logging.getLogger(__name__)


class ModeGate:
    """Blocked mode ids from the monitor; ``choose`` re-picks the contract's mode."""

    def __init__(self) -> None:
        self.blocked: set[int] = set()

    def on_violation(self, msg: ContractViolation) -> None:
        if msg.violated:
            self.blocked.add(msg.mode_id)
        else:
            self.blocked.discard(msg.mode_id)

    def choose(self, chosen: int, mode_ids: list[int], costs: list[float], feasible: list[bool]) -> int:
        """``chosen`` if allowed, else the allowed feasible mode of least cost (argmin of
        J*_(delta,eps) over the modes not blocked); ``chosen`` when none is."""
        if chosen not in self.blocked:
            return chosen
        allowed = [(c, m) for m, c, ok in zip(mode_ids, costs, feasible, strict=True)
                   if ok and m not in self.blocked and math.isfinite(c)]
        if not allowed:
            return chosen
        return min(allowed)[1]

    def apply(self, out, mode_ids: list[int], profile: ContractProfile):
        """The controller's StepOutput with its contract (mode, delta, epsilon from the
        profile) and status.chosen_mode moved off a blocked mode; unchanged when allowed.
        mode_ids: the modes that status.costs / feasible are indexed by."""
        st = out.status
        mode = self.choose(st.chosen_mode, mode_ids, st.costs, st.feasible)
        if mode == st.chosen_mode:
            return out
        log.info("mode %d blocked by the contract monitor: contract for mode %d", st.chosen_mode, mode)
        m = profile.mode(mode)
        contract = msgspec.structs.replace(out.contract, mode_id=mode, delta_s=m.delta_s, epsilon_m=m.epsilon_m)
        status = msgspec.structs.replace(st, chosen_mode=mode, flags=[*st.flags, "mode_blocked"])
        return type(out)(out.setpoint, contract, status, out.u)
