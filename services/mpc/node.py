"""The MPC node: on each StateEstimate for frame k (kind "frame"), call the controller
core and publish AttitudeSetpoint (apply_at_ns = t_s,k + delta_k), Contract for frame
k+1 and ControllerStatus. The previous input u_{k-1} is the last one this node sent."""
from __future__ import annotations

import numpy as np

from schemas.messages import AttitudeSetpoint, Contract, ControllerStatus, StateEstimate
from schemas.profile import load_profile
from services.mpc.config import MpcConfig
from services.mpc.controller import ContractController
from services.runtime.node import Node, run_node


class MpcNode(Node):
    """contract MPC node (RAMPC / SAMPC / error-aware / baselines)"""

    service = "mpc"
    config_type = MpcConfig

    def setup(self) -> None:
        profile = load_profile(self.config.profile_path)
        self.core = ContractController(self.config, profile)
        self.u_prev = np.zeros(3)
        self.mode_k = self.config.initial_mode
        self.last_frame = -1
        self.pub_sp = self.publisher(AttitudeSetpoint)
        self.pub_contract = self.publisher(Contract)
        self.pub_status = self.publisher(ControllerStatus)
        self.subscribe(StateEstimate, self.on_estimate, latest=True)

    def on_estimate(self, msg: StateEstimate) -> None:
        if msg.kind != "frame" or msg.frame_seq <= self.last_frame:
            self.ratelog.warning("ignored", "ignoring estimate (kind %s, frame %d <= %d)",
                                 msg.kind, msg.frame_seq, self.last_frame)
            return
        self.last_frame = msg.frame_seq
        x_hat = np.array(msg.position_ned_m + msg.velocity_ned_mps, float)
        mode_k = msg.mode_id if msg.mode_id in {m.id for m in self.core.modes} else self.mode_k
        out = self.core.step(x_hat, msg.stamp_ns, msg.frame_seq, mode_k, self.u_prev)
        if out.setpoint is not None:
            self.pub_sp.put(out.setpoint)
            self.u_prev = out.u
        self.health.flag("mpc_fallback", bool(out.status.fallback))
        self.health.flag("nan_estimate", "nan_estimate" in out.status.flags)
        self.mode_k = out.contract.mode_id
        self.pub_contract.put(out.contract)
        self.pub_status.put(out.status)


def main(argv: list[str]) -> int:
    return run_node(MpcNode, argv, prog="contractflight mpc run")
