"""The two baselines of the issue (the report's "MPC that does not leverage co-design"):

(a) fixed-mode RMPC: the robust design of RAMPC, delay-aware (B1/B2 of that mode's
    delta), with the horizon mode fixed to one mode: ``fixed_rmpc_selector``;
(b) classical MPC at a fixed mode: zero-delay model, no W and no E tightening (a
    controller designed by separation of concerns): ``classical_selector`` over the
    "classical" design (built with kind="classical"): the LQR (DARE) gain of the
    MPC's (Q, R) and Z itself as terminal constraint (modesets.nominal_terminal).

A baseline is refused (ValueError) when a terminal set does not contain the region the
reference reaches (its positions at hover: v = 0, u = hover input): it would force the
MPC to plan toward a point instead of the reference, which is what broke the classical
baseline's old, deadbeat-gain invariant set (a +-3 cm cube at the room centre).
"""
from __future__ import annotations

import numpy as np

from services.mpc.config import MpcConfig
from services.mpc.modesets import Design
from services.mpc.rampc import ModeSelector
from services.mpc.tracking_set import admits_hover


def mode_index(design: Design, mode_id: int) -> int:
    for i, m in enumerate(design.modes):
        if m.mode_id == mode_id:
            return i
    raise KeyError(f"no usable mode {mode_id}; modes are {[m.mode_id for m in design.modes]}")


def fixed_rmpc_selector(robust: Design, config: MpcConfig, mode_id: int) -> ModeSelector:
    if robust.kind != "robust":
        raise ValueError("fixed-mode RMPC needs the robust design")
    return ModeSelector(robust, config, allowed=[mode_index(robust, mode_id)], alpha=0.0)


def reference_points(positions_ned_m: np.ndarray) -> list[np.ndarray]:
    """Per axis, the (p, v, u) points of the reference's region at hover: (p, 0, 0) for
    the axis's min and max reference position (each axis's Z_f is convex, so its two
    ends suffice for the segment between them)."""
    pos = np.asarray(positions_ned_m, float)
    return [np.array([[pos[:, a].min(), 0.0, 0.0], [pos[:, a].max(), 0.0, 0.0]]) for a in range(3)]


def refuse_uncovered_reference(design: Design, mode_id: int, positions_ned_m: np.ndarray) -> None:
    """ValueError unless Z_f of (mode, mode) contains the reference's region on every axis."""
    j = mode_index(design, mode_id)
    for axis, (zf, pts) in enumerate(zip(design.pairs[(j, j)].terminal, reference_points(positions_ned_m),
                                         strict=True)):
        if zf.H.shape[1] == 4:   # the tracking set: hover at p for some steady state p_s
            bad = [p for p in pts if not admits_hover(zf, float(p[0]), tol=1e-6)]
        else:
            bad = [p for p in pts if not zf.contains(p, tol=1e-6)]
        if bad:
            lo, hi = zf.bounding_box()
            raise ValueError(f"{design.kind} design, mode {mode_id}: the terminal set on axis {axis} "
                             f"(position {lo[0]:.3f}..{hi[0]:.3f} m) does not contain the reference's "
                             f"hover point at {bad[0][0]:.3f} m: the baseline is refused")


def classical_selector(classical: Design, config: MpcConfig, mode_id: int,
                       reference_ned_m: np.ndarray | None = None) -> ModeSelector:
    """reference_ned_m: (n, 3) positions the reference flies through (checked when given)."""
    if classical.kind != "classical":
        raise ValueError("classical MPC needs the classical design (kind='classical')")
    if reference_ned_m is not None:
        refuse_uncovered_reference(classical, mode_id, reference_ned_m)
    return ModeSelector(classical, config, allowed=[mode_index(classical, mode_id)], alpha=0.0)
