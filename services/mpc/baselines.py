"""The two baselines of the issue (the report's "MPC that does not leverage co-design"):

(a) fixed-mode RMPC: the robust design of RAMPC, delay-aware (B1/B2 of that mode's
    delta), with the horizon mode fixed to one mode: ``fixed_rmpc_selector``;
(b) classical MPC at a fixed mode: zero-delay model, no W and no E tightening (a
    controller designed by separation of concerns): ``classical_selector`` over the
    "classical" design (built with kind="classical").
"""
from __future__ import annotations

from services.mpc.config import MpcConfig
from services.mpc.modesets import Design
from services.mpc.rampc import ModeSelector


def mode_index(design: Design, mode_id: int) -> int:
    for i, m in enumerate(design.modes):
        if m.mode_id == mode_id:
            return i
    raise KeyError(f"no usable mode {mode_id}; modes are {[m.mode_id for m in design.modes]}")


def fixed_rmpc_selector(robust: Design, config: MpcConfig, mode_id: int) -> ModeSelector:
    if robust.kind != "robust":
        raise ValueError("fixed-mode RMPC needs the robust design")
    return ModeSelector(robust, config, allowed=[mode_index(robust, mode_id)], alpha=0.0)


def classical_selector(classical: Design, config: MpcConfig, mode_id: int) -> ModeSelector:
    if classical.kind != "classical":
        raise ValueError("classical MPC needs the classical design (kind='classical')")
    return ModeSelector(classical, config, allowed=[mode_index(classical, mode_id)], alpha=0.0)
