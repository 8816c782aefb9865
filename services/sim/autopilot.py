"""The autopilot's state machine, a pure core: arming, flight modes, external attitude
setpoints with logical execution time, and the offboard / guided loss failsafes of the
two personalities. ``update(t_ns, state)`` runs once per control cycle and returns what
the attitude controller must track.

PX4 personality (commander + mavlink_receiver + flight_mode_manager behaviour):
- OFFBOARD is accepted only when setpoints have streamed for >= 1 s (OFFBOARD_WARMUP_S)
  without a gap longer than COM_OF_LOSS_T; every accepted setpoint is proof of life.
- In OFFBOARD, no setpoint for COM_OF_LOSS_T -> failsafe to COM_OBL_RC_ACT's mode
  (0 POSCTL hold, 1 ALTCTL, 4 AUTO.LAND, 5 AUTO.LOITER; anything else -> AUTO.LAND).
- SET_ATTITUDE_TARGET thrust is normalised 0..1 (MPC_THR_HOVER = hover).
ArduPilot personality (ArduCopter mode_guided.cpp angle control):
- GUIDED / GUIDED_NOGPS take attitude targets. Thrust is a climb rate by default
  (0.5 = hold, 1 = +WPNAV_SPEED_UP, 0 = -WPNAV_SPEED_DN), or thrust 0..1 when GUID_OPTIONS
  bit 3 is set; on the ground only a positive climb rate / thrust takes off.
- No target for GUID_TIMEOUT -> level (yaw kept), climb rate 0, still in the mode.
LET (DESIGN.md §1): a setpoint with apply_at_ns in the future waits until then; one that
arrives after its apply_at_ns is applied at once and counted in ``late_setpoints``.
"""
from __future__ import annotations

import bisect
import logging
import math

import msgspec

from services.sim.flight_modes import (ARDUPILOT_MODES, PX4_MODES, PX4_RC_MODES, FlightMode,
                                       mode_by_custom, mode_by_name)
from services.sim.hold_control import HoldController
from services.sim.params import ParamStore, ardupilot_params, px4_params
from services.sim.physics import BodyState
from services.sim.quaternion import level_with_yaw, qnormalize, yaw_of
from services.sim.vehicle import HoldGains

log = logging.getLogger(__name__)

OFFBOARD_WARMUP_S = 1.0
GUID_OPTIONS_THRUST_BIT = 1 << 3
LAND_DISARM_DEFAULT_S = 2.0


class Setpoint(msgspec.Struct, kw_only=True):
    """An external attitude setpoint as the autopilot stores it.

    q_wxyz: attitude or None (rates mode); rates_radps: body rates or None;
    thrust: the raw MAVLink thrust (personality semantics) or None (keep the last);
    received_ns / apply_at_ns: stack time of arrival / of application [ns].
    """

    q_wxyz: tuple[float, float, float, float] | None
    rates_radps: tuple[float, float, float] | None
    thrust: float | None
    received_ns: int
    apply_at_ns: int


class ControlDemand(msgspec.Struct, kw_only=True):
    """What the inner loops track this cycle. armed False -> motors off."""

    armed: bool
    q_sp: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    thrust_norm: float = 0.0
    rates_sp: tuple[float, float, float] | None = None
    landed: bool = True


class CommandResult(msgspec.Struct):
    """accepted: MAV_RESULT_ACCEPTED, else denied with ``reason``."""

    accepted: bool
    reason: str = ""
    unsupported: bool = False


class Autopilot:
    """One personality ("px4" or "ardupilot"); see the module doc for the rules."""

    def __init__(self, personality: str, hover_thrust: float, hold: HoldGains,
                 t_boot_ns: int = 0) -> None:
        if personality not in ("px4", "ardupilot"):
            raise ValueError(f"personality must be 'px4' or 'ardupilot', not {personality!r}")
        self.personality = personality
        self.modes = PX4_MODES if personality == "px4" else ARDUPILOT_MODES
        specs = px4_params(hover_thrust) if personality == "px4" else ardupilot_params(hover_thrust)
        self.params = ParamStore(specs)
        self.hold = HoldController(hold)
        self.t_boot_ns = t_boot_ns
        self.mode: FlightMode = mode_by_name(self.modes, "AUTO.LOITER" if personality == "px4" else "STABILIZE")
        self.armed = False
        self.failsafe = ""
        self.events: list[str] = []          # STATUSTEXT lines for the endpoint to send
        self.late_setpoints = 0
        self.accepted_setpoints = 0
        self.rejected_setpoints = 0
        self._pending: list[tuple[int, int, Setpoint]] = []   # (apply_at, n, sp), sorted
        self._n = 0
        self._active: Setpoint | None = None
        self._thrust = 0.0
        self._last_sp_ns: int | None = None
        self._stream_start_ns: int | None = None
        self._hold_ne: tuple[float, float] | None = None
        self._hold_d: float | None = None
        self._yaw_hold = 0.0
        self._landed_since_ns: int | None = None
        self._last_t_ns = t_boot_ns
        self._last_state: BodyState | None = None
        self._airborne = False

    # -- parameters ---------------------------------------------------------------------
    @property
    def hover_thrust(self) -> float:
        return self.params["MPC_THR_HOVER" if self.personality == "px4" else "MOT_THST_HOVER"]

    def _timeout_s(self) -> float:
        return self.params["COM_OF_LOSS_T" if self.personality == "px4" else "GUID_TIMEOUT"]

    def _say(self, text: str) -> None:
        log.info("%s autopilot: %s", self.personality, text)
        self.events.append(text)

    # -- setpoints (LET) -----------------------------------------------------------------
    def attitude_target(self, t_ns: int, q_wxyz=None, rates_radps=None, thrust=None,
                        apply_at_ns: int | None = None) -> bool:
        """Offer a setpoint; False (and counted) if it is malformed (NaN, zero quaternion,
        nothing to apply). Accepted ones are proof of life for offboard / guided."""
        if q_wxyz is not None:
            n = math.sqrt(sum(c * c for c in q_wxyz)) if all(math.isfinite(c) for c in q_wxyz) else 0.0
            if not (0.5 < n < 1.5):
                self.rejected_setpoints += 1
                return False
            q_wxyz = qnormalize(tuple(float(c) for c in q_wxyz))
        if rates_radps is not None and not all(math.isfinite(c) for c in rates_radps):
            self.rejected_setpoints += 1
            return False
        if (thrust is not None and not math.isfinite(thrust)) or (q_wxyz is None and rates_radps is None
                                                                   and thrust is None):
            self.rejected_setpoints += 1
            return False
        self.accepted_setpoints += 1
        if self._last_sp_ns is None or t_ns - self._last_sp_ns > self._timeout_s() * 1e9:
            self._stream_start_ns = t_ns
        self._last_sp_ns = t_ns
        at = t_ns if apply_at_ns is None else int(apply_at_ns)
        if at < t_ns:
            self.late_setpoints += 1
            at = t_ns
        sp = Setpoint(q_wxyz=q_wxyz, rates_radps=None if rates_radps is None else tuple(rates_radps),
                      thrust=None if thrust is None else float(thrust), received_ns=t_ns, apply_at_ns=at)
        self._n += 1
        bisect.insort(self._pending, (at, self._n, sp))
        return True

    def next_apply_ns(self) -> int | None:
        """apply_at_ns of the earliest pending setpoint (the simulator steps to it exactly)."""
        return self._pending[0][0] if self._pending else None

    def _apply_due(self, t_ns: int) -> None:
        while self._pending and self._pending[0][0] <= t_ns:
            sp = self._pending.pop(0)[2]
            if sp.q_wxyz is None and sp.rates_radps is None and self._active is not None:
                sp.q_wxyz, sp.rates_radps = self._active.q_wxyz, self._active.rates_radps
            if sp.thrust is None:
                sp.thrust = self._active.thrust if self._active is not None else None
            self._active = sp

    def setpoint_streaming(self, t_ns: int) -> bool:
        """PX4's offboard availability: a stream >= 1 s old whose last message is fresh."""
        if self._last_sp_ns is None or self._stream_start_ns is None:
            return False
        fresh = t_ns - self._last_sp_ns <= self._timeout_s() * 1e9
        return fresh and t_ns - self._stream_start_ns >= OFFBOARD_WARMUP_S * 1e9

    # -- commands ------------------------------------------------------------------------
    def arm(self, t_ns: int, arm: bool, force: bool = False) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM. Disarming in the air needs force (21196)."""
        if not arm:
            st = self._last_state
            if self.armed and st is not None and not st.on_ground and not force:
                return CommandResult(False, "disarm refused: vehicle in the air")
            if self.armed:
                self._say("Disarmed by external command")
            self.armed = False
            return CommandResult(True)
        if self.armed:
            return CommandResult(True)
        if self.mode.behaviour == "land":
            return CommandResult(False, f"arming refused in {self.mode.name}")
        if self.mode.name == "OFFBOARD" and not self.setpoint_streaming(t_ns):
            return CommandResult(False, "arming refused: no offboard signal")
        self.armed = True
        self.hold.reset()
        self._capture_hold()
        self._say("Armed by external command")
        return CommandResult(True)

    def set_mode(self, t_ns: int, custom_mode: int) -> CommandResult:
        """Switch to the mode with this custom_mode (DO_SET_MODE / SET_MODE)."""
        mode = mode_by_custom(self.modes, int(custom_mode))
        if mode is None:
            if self.personality == "px4" and custom_mode in PX4_RC_MODES:
                return CommandResult(False, f"{PX4_RC_MODES[custom_mode]} needs RC (none in the sim)")
            return CommandResult(False, f"unsupported custom_mode {custom_mode}", unsupported=True)
        if mode.name == "OFFBOARD" and not self.setpoint_streaming(t_ns):
            return CommandResult(False, "OFFBOARD refused: no setpoint stream for >= 1 s")
        self._enter(mode)
        return CommandResult(True)

    def set_mode_by_name(self, t_ns: int, name: str) -> CommandResult:
        mode = mode_by_name(self.modes, name)
        if mode is None:
            return CommandResult(False, f"unknown mode {name!r}", unsupported=True)
        return self.set_mode(t_ns, mode.custom_mode)

    def land(self, t_ns: int) -> CommandResult:
        """MAV_CMD_NAV_LAND: switch to the personality's land mode."""
        return self.set_mode_by_name(t_ns, "AUTO.LAND" if self.personality == "px4" else "LAND")

    def _enter(self, mode: FlightMode) -> None:
        if mode.name != self.mode.name:
            self._say(f"mode {self.mode.name} -> {mode.name}")
        self.mode = mode
        if mode.behaviour != "attitude":
            self.failsafe = "" if not self.failsafe.startswith("offboard") else self.failsafe
        else:
            self.failsafe = ""
        self._capture_hold()

    def _capture_hold(self) -> None:
        st = self._last_state
        if st is None:
            self._hold_ne, self._hold_d, self._yaw_hold = (0.0, 0.0), 0.0, 0.0
            return
        self._hold_ne = (st.position_ned_m[0], st.position_ned_m[1])
        self._hold_d = st.position_ned_m[2]
        self._yaw_hold = yaw_of(st.q_wxyz)

    # -- the control cycle ---------------------------------------------------------------
    def update(self, t_ns: int, state: BodyState, dt_s: float) -> ControlDemand:
        """Apply due setpoints, run the failsafes and the mode's behaviour."""
        self._last_state = state
        self._last_t_ns = t_ns
        self._apply_due(t_ns)
        self._check_offboard_loss(t_ns)
        self._check_landed(t_ns, state)
        if not self.armed:
            return ControlDemand(armed=False)
        b = self.mode.behaviour
        if b == "attitude":
            return self._attitude_demand(t_ns, state, dt_s)
        if state.on_ground and b != "land" or b == "stabilize":
            return ControlDemand(armed=True, q_sp=level_with_yaw(self._yaw_hold), thrust_norm=0.0)
        if b == "land":
            q, thr = self.hold.update(state, dt_s, self.hover_thrust, self._yaw_hold,
                                      target_ne=self._hold_ne, vd_sp=self._land_speed())
        else:
            q, thr = self.hold.update(state, dt_s, self.hover_thrust, self._yaw_hold,
                                      target_ne=self._hold_ne if b == "position" else None,
                                      target_d=self._hold_d)
        return ControlDemand(armed=True, q_sp=q, thrust_norm=thr, landed=state.on_ground)

    def _land_speed(self) -> float:
        return 0.7 if self.personality == "px4" else self.params["LAND_SPEED"] / 100.0

    def _attitude_demand(self, t_ns: int, st: BodyState, dt_s: float) -> ControlDemand:
        sp = self._active
        fresh = self._last_sp_ns is not None and t_ns - self._last_sp_ns <= self._timeout_s() * 1e9
        if self.personality == "ardupilot":
            return self._guided_demand(sp, fresh, st, dt_s)
        if sp is None:
            return ControlDemand(armed=True, q_sp=level_with_yaw(self._yaw_hold), thrust_norm=0.0)
        thrust = min(max(sp.thrust if sp.thrust is not None else 0.0, 0.0), 1.0)
        q = sp.q_wxyz if sp.q_wxyz is not None else st.q_wxyz
        rates = sp.rates_radps if sp.q_wxyz is None else None
        return ControlDemand(armed=True, q_sp=q, thrust_norm=thrust, rates_sp=rates,
                             landed=st.on_ground and thrust < self.hover_thrust)

    def _guided_demand(self, sp: Setpoint | None, fresh: bool, st: BodyState, dt_s: float) -> ControlDemand:
        """ArduCopter angle control: climb rate (default) or thrust; timeout levels and holds."""
        if sp is None or not fresh:
            if sp is not None and self.failsafe != "guided_timeout":
                self.failsafe = "guided_timeout"
                self._say("Guided attitude target timed out: level, climb rate 0")
            if st.on_ground:
                return ControlDemand(armed=True, q_sp=level_with_yaw(self._yaw_hold), thrust_norm=0.0)
            yaw = yaw_of(sp.q_wxyz) if sp is not None and sp.q_wxyz is not None else self._yaw_hold
            q, thr = self.hold.update(st, dt_s, self.hover_thrust, yaw, vd_sp=0.0)
            return ControlDemand(armed=True, q_sp=q, thrust_norm=thr, landed=False)
        self.failsafe = ""
        q = sp.q_wxyz if sp.q_wxyz is not None else st.q_wxyz
        rates = sp.rates_radps if sp.q_wxyz is None else None
        raw = sp.thrust if sp.thrust is not None else 0.5
        if int(self.params["GUID_OPTIONS"]) & GUID_OPTIONS_THRUST_BIT:
            thrust = min(max(raw, 0.0), 1.0)
            return ControlDemand(armed=True, q_sp=q, thrust_norm=thrust, rates_sp=rates,
                                 landed=st.on_ground and thrust < self.hover_thrust)
        up, dn = self.params["WPNAV_SPEED_UP"] / 100.0, self.params["WPNAV_SPEED_DN"] / 100.0
        climb = (raw - 0.5) * 2.0 * (up if raw >= 0.5 else dn)
        if st.on_ground and climb <= 0.0:
            self.hold.reset()
            return ControlDemand(armed=True, q_sp=level_with_yaw(yaw_of(q)), thrust_norm=0.0)
        _, thr = self.hold.update(st, dt_s, self.hover_thrust, yaw_of(q), vd_sp=-climb)
        cos_tilt = max(0.5, 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]))
        return ControlDemand(armed=True, q_sp=q, thrust_norm=min(1.0, thr / cos_tilt), rates_sp=rates,
                             landed=False)

    def _check_offboard_loss(self, t_ns: int) -> None:
        """PX4: OFFBOARD without a setpoint for COM_OF_LOSS_T -> COM_OBL_RC_ACT mode."""
        if self.personality != "px4" or self.mode.name != "OFFBOARD":
            return
        if self._last_sp_ns is not None and t_ns - self._last_sp_ns <= self._timeout_s() * 1e9:
            return
        action = int(self.params["COM_OBL_RC_ACT"])
        name = {0: "POSCTL", 1: "ALTCTL", 4: "AUTO.LAND", 5: "AUTO.LOITER"}.get(action, "AUTO.LAND")
        self._say(f"Failsafe: offboard lost, switching to {name}")
        self._enter(mode_by_name(self.modes, name))
        self.failsafe = "offboard_lost"

    def _check_landed(self, t_ns: int, st: BodyState) -> None:
        """Auto-disarm after touchdown (PX4 COM_DISARM_LAND; ArduPilot in LAND)."""
        if not self.armed or not st.on_ground:
            self._landed_since_ns = None
            if not st.on_ground:
                self._airborne = True
            return
        if not self._airborne:
            return
        if self.personality == "ardupilot" and self.mode.behaviour != "land":
            return
        delay = self.params.get("COM_DISARM_LAND", 1.0) if self.personality == "px4" else 1.0
        if delay < 0:
            return
        if self._landed_since_ns is None:
            self._landed_since_ns = t_ns
        elif t_ns - self._landed_since_ns >= delay * 1e9:
            self.armed = False
            self._airborne = False
            self._say("Landing detected, disarmed")

    # -- what the heartbeat says ------------------------------------------------------------
    def boot_ms(self, t_ns: int) -> int:
        return max(0, (t_ns - self.t_boot_ns) // 1_000_000)

    def setpoint_age_s(self, t_ns: int) -> float:
        return math.inf if self._last_sp_ns is None else (t_ns - self._last_sp_ns) / 1e9
