"""The PX4 personality of the sim autopilot (commander + mavlink_receiver + flight_mode_manager
behaviour):

- OFFBOARD is accepted (and arming in it) only when the offboard signal is available: the
  last setpoint arrived within COM_OF_LOSS_T (commander's OffboardChecks: no minimum stream
  length, so MAVSDK's "one setpoint, then Offboard.start()" works, as on real PX4);
  every accepted setpoint is proof of life.
- In OFFBOARD, no setpoint for COM_OF_LOSS_T -> failsafe to COM_OBL_RC_ACT's mode
  (0 POSCTL hold, 1 ALTCTL, 4 AUTO.LAND, 5 AUTO.LOITER; anything else -> AUTO.LAND).
- SET_ATTITUDE_TARGET thrust is normalised 0..1 (MPC_THR_HOVER = hover).
- MAV_CMD_NAV_TAKEOFF (armed): AUTO.TAKEOFF climbs MIS_TAKEOFF_ALT over the take-off point
  (param7, an altitude AMSL, is read as a height over the take-off point when finite: the
  sim has no geodetic frame), then AUTO.LOITER, as navigator's takeoff does.
- MANUAL, ACRO and STABILIZED need RC sticks: refused (the sim has no RC), as PX4 refuses them.
- Auto-disarm COM_DISARM_LAND s after touchdown (< 0: never); AUTO.LAND descends at 0.7 m/s
  (MPC_LAND_SPEED's default).
"""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav  # common is its subset: one dialect loaded

from schemas.mavlink_protocol import (
    HOVER_THRUST_PARAM,
    OFFBOARD_LOSS_TIMEOUT_PARAM,
    OFFBOARD_MODE,
    PX4,
    px4_custom_mode,
)
from services.sim.autopilot import Autopilot, ControlDemand
from services.sim.flight_modes import PX4_MODES, PX4_RC_MODES
from services.sim.params import ParamSpec, px4_params
from services.sim.physics import BodyState

#: how long a setpoint stream must have run before OFFBOARD (PX4's OffboardChecks: none) [s]
OFFBOARD_WARMUP_S = 0.0
MPC_LAND_SPEED_MPS = 0.7
#: COM_OBL_RC_ACT -> the mode the offboard-loss failsafe switches to (others: AUTO.LAND)
OFFBOARD_LOSS_ACTION = {0: "POSCTL", 1: "ALTCTL", 4: "AUTO.LAND", 5: "AUTO.LOITER"}


class Px4:
    name: str = PX4
    modes = PX4_MODES
    initial_mode = "AUTO.LOITER"
    land_mode = "AUTO.LAND"
    offboard_mode = OFFBOARD_MODE[PX4]
    hover_param = HOVER_THRUST_PARAM[PX4]
    timeout_param = OFFBOARD_LOSS_TIMEOUT_PARAM[PX4]
    mav_autopilot = mav.MAV_AUTOPILOT_PX4
    flight_sw_version = 1 << 24
    params_bytewise = True
    legacy_data_streams = False
    stream_gated_modes = frozenset({OFFBOARD_MODE[PX4]})
    stream_warmup_s = OFFBOARD_WARMUP_S
    takeoff_mode: str | None = "AUTO.TAKEOFF"
    takeoff_alt_param = "MIS_TAKEOFF_ALT"
    loiter_mode = "AUTO.LOITER"

    def param_specs(self, hover_thrust: float) -> list[ParamSpec]:
        return px4_params(hover_thrust)

    def set_mode_custom(self, param2: float, param3: float) -> int:
        """DO_SET_MODE: param2 = main mode, param3 = sub mode (px4_custom_mode.h)."""
        return px4_custom_mode(int(param2), int(param3))

    def mode_refusal(self, custom_mode: int) -> str | None:
        if custom_mode in PX4_RC_MODES:
            return f"{PX4_RC_MODES[custom_mode]} needs RC (none in the sim)"
        return None

    def offboard_demand(self, ap: Autopilot, t_ns: int, st: BodyState, dt_s: float) -> ControlDemand:
        """The setpoint in force, thrust clipped to 0..1; level idle before the first one."""
        sp = ap.active
        if sp is None:
            return ap.level_idle()
        thrust = min(max(sp.thrust if sp.thrust is not None else 0.0, 0.0), 1.0)
        q = sp.q_wxyz if sp.q_wxyz is not None else st.q_wxyz
        rates = sp.rates_radps if sp.q_wxyz is None else None
        return ControlDemand(armed=True, q_sp=q, thrust_norm=thrust, rates_sp=rates,
                             landed=st.on_ground and thrust < ap.hover_thrust)

    def check_loss(self, ap: Autopilot, t_ns: int) -> None:
        """OFFBOARD without a setpoint for COM_OF_LOSS_T -> COM_OBL_RC_ACT's mode."""
        if ap.mode.name != "OFFBOARD" or ap.setpoint_fresh(t_ns):
            return
        name = OFFBOARD_LOSS_ACTION.get(int(ap.params["COM_OBL_RC_ACT"]), "AUTO.LAND")
        ap.say(f"Failsafe: offboard lost, switching to {name}")
        ap.enter(ap.mode_named(name))
        ap.failsafe = "offboard_lost"

    def land_disarm_delay_s(self, ap: Autopilot) -> float | None:
        return ap.params.get("COM_DISARM_LAND", 1.0)

    def land_speed_mps(self, ap: Autopilot) -> float:
        return MPC_LAND_SPEED_MPS

    def prepare_offboard(self, ap: Autopilot) -> None:
        """Nothing to set: PX4's thrust is normalised already."""
