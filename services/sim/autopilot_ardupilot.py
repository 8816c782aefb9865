"""The ArduPilot personality of the sim autopilot (ArduCopter mode_guided.cpp angle control):

- GUIDED / GUIDED_NOGPS take attitude targets. Thrust is a climb rate by default
  (0.5 = hold, 1 = +WPNAV_SPEED_UP, 0 = -WPNAV_SPEED_DN), or thrust 0..1 when GUID_OPTIONS
  bit 3 is set; on the ground only a positive climb rate / thrust takes off.
- No target for GUID_TIMEOUT -> level (yaw kept), climb rate 0, still in the mode.
- Auto-disarm 1 s after touchdown in LAND only; LAND descends at LAND_SPEED.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav  # common is its subset: one dialect loaded

from schemas.frames import yaw_of
from schemas.mavlink_protocol import (
    ARDUPILOT,
    GUID_OPTIONS_PARAM,
    GUID_OPTIONS_THRUST_BIT,
    HOVER_THRUST_PARAM,
    OFFBOARD_LOSS_TIMEOUT_PARAM,
    OFFBOARD_MODE,
    guid_options_with_thrust,
)
from services.sim.autopilot import Autopilot, ControlDemand, Setpoint
from services.sim.flight_modes import ARDUPILOT_MODES
from services.sim.params import ParamSpec, ardupilot_params
from services.sim.physics import BodyState

LAND_DISARM_DELAY_S = 1.0


class ArduPilot:
    name: str = ARDUPILOT
    modes = ARDUPILOT_MODES
    initial_mode = "STABILIZE"
    land_mode = "LAND"
    offboard_mode = OFFBOARD_MODE[ARDUPILOT]
    hover_param = HOVER_THRUST_PARAM[ARDUPILOT]
    timeout_param = OFFBOARD_LOSS_TIMEOUT_PARAM[ARDUPILOT]
    mav_autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    flight_sw_version = 4 << 24
    params_bytewise = False
    legacy_data_streams = True
    stream_gated_modes: frozenset[str] = frozenset()
    stream_warmup_s = 0.0
    takeoff_mode: str | None = None     # ArduCopter's GUIDED take-off is not modelled
    takeoff_alt_param = ""
    loiter_mode = "LOITER"

    def param_specs(self, hover_thrust: float) -> list[ParamSpec]:
        return ardupilot_params(hover_thrust)

    def set_mode_custom(self, param2: float, param3: float) -> int:
        """DO_SET_MODE: param2 = the ArduCopter mode number."""
        return int(param2)

    def mode_refusal(self, custom_mode: int) -> str | None:
        return None

    def offboard_demand(self, ap: Autopilot, t_ns: int, st: BodyState, dt_s: float) -> ControlDemand:
        """Angle control with climb-rate (default) or thrust; a timed-out target levels and holds."""
        sp = ap.active
        if sp is None or not ap.setpoint_fresh(t_ns):
            return self._timed_out(ap, sp, st, dt_s)
        ap.failsafe = ""
        q = sp.q_wxyz if sp.q_wxyz is not None else st.q_wxyz
        rates = sp.rates_radps if sp.q_wxyz is None else None
        raw = sp.thrust if sp.thrust is not None else 0.5
        if int(ap.params[GUID_OPTIONS_PARAM]) & GUID_OPTIONS_THRUST_BIT:
            thrust = min(max(raw, 0.0), 1.0)
            return ControlDemand(armed=True, q_sp=q, thrust_norm=thrust, rates_sp=rates,
                                 landed=st.on_ground and thrust < ap.hover_thrust)
        up, dn = ap.params["WPNAV_SPEED_UP"] / 100.0, ap.params["WPNAV_SPEED_DN"] / 100.0
        climb = (raw - 0.5) * 2.0 * (up if raw >= 0.5 else dn)
        if st.on_ground and climb <= 0.0:
            ap.hold.reset()
            return ap.level_idle(yaw_of(q))
        _, thr = ap.hold.update(st, dt_s, ap.hover_thrust, yaw_of(q), vd_sp=-climb)
        cos_tilt = max(0.5, 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
        return ControlDemand(armed=True, q_sp=q, thrust_norm=min(1.0, thr / cos_tilt), rates_sp=rates,
                             landed=False)

    def _timed_out(self, ap: Autopilot, sp: Setpoint | None, st: BodyState, dt_s: float) -> ControlDemand:
        """GUID_TIMEOUT: level, keep the target's yaw, climb rate 0."""
        if sp is not None and ap.failsafe != "guided_timeout":
            ap.failsafe = "guided_timeout"
            ap.say("Guided attitude target timed out: level, climb rate 0")
        if st.on_ground:
            return ap.level_idle()
        yaw = yaw_of(sp.q_wxyz) if sp is not None and sp.q_wxyz is not None else ap.yaw_hold
        q, thr = ap.hold.update(st, dt_s, ap.hover_thrust, yaw, vd_sp=0.0)
        return ControlDemand(armed=True, q_sp=q, thrust_norm=thr, landed=False)

    def check_loss(self, ap: Autopilot, t_ns: int) -> None:
        """No mode switch on a lost target: GUID_TIMEOUT acts inside the mode (_timed_out)."""

    def land_disarm_delay_s(self, ap: Autopilot) -> float | None:
        return LAND_DISARM_DELAY_S if ap.mode.behaviour == "land" else None

    def land_speed_mps(self, ap: Autopilot) -> float:
        return ap.params["LAND_SPEED"] / 100.0

    def prepare_offboard(self, ap: Autopilot) -> None:
        """Set GUID_OPTIONS bit 3, so thrust is normalised like PX4's."""
        ap.params.set(GUID_OPTIONS_PARAM, float(guid_options_with_thrust(int(ap.params[GUID_OPTIONS_PARAM]), True)))
