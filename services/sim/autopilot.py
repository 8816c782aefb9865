"""The autopilot's state machine, a pure core shared by both personalities: arming, flight
modes, external attitude setpoints and the auto-disarm after landing. ``update(t_ns,
state, dt_s)`` runs once per control cycle and returns what the attitude controller
must track. What differs between PX4 and ArduPilot (mode table, parameters, thrust
semantics, loss failsafes) is a ``Personality`` (autopilot_px4.py, autopilot_ardupilot.py).

Setpoints are applied when they are received, as a real autopilot does (PX4's
mavlink_receiver publishes the setpoint at once): the logical execution time is the
companion's job (the bridge's LET scheduler sends each setpoint at its apply_at).
"""
from __future__ import annotations

import logging
import math
from typing import Protocol

import msgspec

from schemas.frames import level_with_yaw, qnormalize, yaw_of
from services.sim.flight_modes import FlightMode, mode_by_custom, mode_by_name
from services.sim.hold_control import HoldController
from services.sim.params import ParamSpec, ParamStore
from services.sim.physics import BodyState
from services.sim.vehicle import HoldGains

log = logging.getLogger(__name__)

#: a take-off is complete within this of its height [m]
TAKEOFF_DONE_M = 0.1


class Setpoint(msgspec.Struct, kw_only=True):
    """An external attitude setpoint as the autopilot stores it.

    q_wxyz: attitude or None (rates mode); rates_radps: body rates or None;
    thrust: the raw MAVLink thrust (personality semantics) or None (keep the last);
    received_ns: stack time of arrival (= of application) [ns].
    """

    q_wxyz: tuple[float, float, float, float] | None
    rates_radps: tuple[float, float, float] | None
    thrust: float | None
    received_ns: int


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


class Personality(Protocol):
    """What one autopilot firmware does its own way. Stateless: the state is the Autopilot's."""

    name: str                     # "px4" | "ardupilot"
    modes: tuple[FlightMode, ...]
    initial_mode: str             # the mode after boot
    land_mode: str                # MAV_CMD_NAV_LAND switches to it
    offboard_mode: str            # where SET_ATTITUDE_TARGET is flown
    hover_param: str              # hover thrust parameter (0..1)
    timeout_param: str            # setpoint-loss timeout parameter [s]
    mav_autopilot: int            # HEARTBEAT.autopilot (MAV_AUTOPILOT_*)
    flight_sw_version: int        # AUTOPILOT_VERSION.flight_sw_version
    params_bytewise: bool         # int parameters travel bytewise in the float (PX4)
    legacy_data_streams: bool     # REQUEST_DATA_STREAM is honoured (ArduPilot)
    stream_gated_modes: frozenset[str]  # entered / armed in only with a setpoint stream (PX4 OFFBOARD)
    stream_warmup_s: float        # how long that stream must have run [s]
    takeoff_mode: str | None      # MAV_CMD_NAV_TAKEOFF flies it (None: refused)
    takeoff_alt_param: str        # its height above the take-off point [m]
    loiter_mode: str              # where a completed take-off goes

    def param_specs(self, hover_thrust: float) -> list[ParamSpec]: ...

    def set_mode_custom(self, param2: float, param3: float) -> int:
        """custom_mode named by MAV_CMD_DO_SET_MODE's param2 / param3."""
        ...

    def mode_refusal(self, custom_mode: int) -> str | None:
        """Why a mode outside the table is refused (None: simply unsupported)."""
        ...

    def offboard_demand(self, ap: Autopilot, t_ns: int, st: BodyState, dt_s: float) -> ControlDemand:
        """The demand in the offboard mode from ``ap.active`` (and its freshness)."""
        ...

    def check_loss(self, ap: Autopilot, t_ns: int) -> None:
        """The setpoint-loss failsafe that switches modes (if the firmware has one)."""
        ...

    def land_disarm_delay_s(self, ap: Autopilot) -> float | None:
        """Auto-disarm delay after touchdown now [s]; None: no auto-disarm in this state."""
        ...

    def land_speed_mps(self, ap: Autopilot) -> float: ...

    def prepare_offboard(self, ap: Autopilot) -> None:
        """What a companion sets before flying attitude targets (in-process start_offboard)."""
        ...


def personality_for(name: str) -> Personality:
    """The Personality of "px4" or "ardupilot"."""
    if name == "px4":
        from services.sim.autopilot_px4 import Px4
        return Px4()
    if name == "ardupilot":
        from services.sim.autopilot_ardupilot import ArduPilot
        return ArduPilot()
    raise ValueError(f"personality must be 'px4' or 'ardupilot', not {name!r}")


def _tuple4(v) -> tuple[float, float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


def _tuple3(v) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _valid_setpoint(q_wxyz, rates_radps, thrust) -> bool:
    """SET_ATTITUDE_TARGET sanity: finite fields, a quaternion of norm ~1, something to apply."""
    if q_wxyz is not None:
        if not all(math.isfinite(c) for c in q_wxyz):
            return False
        if not 0.5 < math.sqrt(sum(c * c for c in q_wxyz)) < 1.5:
            return False
    if rates_radps is not None and not all(math.isfinite(c) for c in rates_radps):
        return False
    if thrust is not None and not math.isfinite(thrust):
        return False
    return not (q_wxyz is None and rates_radps is None and thrust is None)


class Autopilot:
    """One personality ("px4" or "ardupilot"); see the module doc and the personality files."""

    def __init__(self, personality: str, hover_thrust: float, hold: HoldGains,
                 t_boot_ns: int = 0) -> None:
        self.p: Personality = personality_for(personality)
        self.personality = self.p.name
        self.modes = self.p.modes
        self.params = ParamStore(self.p.param_specs(hover_thrust))
        self.hold = HoldController(hold)
        self.t_boot_ns = t_boot_ns
        self.mode: FlightMode = self.mode_named(self.p.initial_mode)
        self.armed = False
        self.failsafe = ""
        self.events: list[str] = []          # STATUSTEXT lines for the endpoint to send
        self.accepted_setpoints = 0
        self.rejected_setpoints = 0
        self._active: Setpoint | None = None
        self._last_sp_ns: int | None = None
        self._stream_start_ns: int | None = None
        self._hold_ne: tuple[float, float] | None = None
        self._hold_d: float | None = None
        self._yaw_hold = 0.0
        self._landed_since_ns: int | None = None
        self._last_state: BodyState | None = None
        self._airborne = False

    # -- parameters and shared helpers of the personalities --------------------------------
    @property
    def hover_thrust(self) -> float:
        return self.params[self.p.hover_param]

    @property
    def active(self) -> Setpoint | None:
        """The setpoint in force (None before the first)."""
        return self._active

    @property
    def yaw_hold(self) -> float:
        return self._yaw_hold

    def timeout_s(self) -> float:
        return self.params[self.p.timeout_param]

    def setpoint_fresh(self, t_ns: int) -> bool:
        """The last setpoint is at most timeout_s old."""
        return self._last_sp_ns is not None and t_ns - self._last_sp_ns <= self.timeout_s() * 1e9

    def say(self, text: str) -> None:
        log.info("%s autopilot: %s", self.personality, text)
        self.events.append(text)

    # -- setpoints ----------------------------------------------------------------------
    def attitude_target(self, t_ns: int, q_wxyz=None, rates_radps=None, thrust=None) -> bool:
        """Apply a setpoint now; False (and counted) if it is malformed (NaN, zero quaternion,
        nothing to apply). Accepted ones are proof of life for offboard / guided. Fields that
        are None keep the previous setpoint's (type_mask "ignore" bits)."""
        if not _valid_setpoint(q_wxyz, rates_radps, thrust):
            self.rejected_setpoints += 1
            return False
        self.accepted_setpoints += 1
        if not self.setpoint_fresh(t_ns):
            self._stream_start_ns = t_ns
        self._last_sp_ns = t_ns
        q = None if q_wxyz is None else qnormalize(_tuple4(q_wxyz))
        rates = None if rates_radps is None else _tuple3(rates_radps)
        prev = self._active
        if q is None and rates is None and prev is not None:
            q, rates = prev.q_wxyz, prev.rates_radps
        if thrust is None and prev is not None:
            thrust = prev.thrust
        self._active = Setpoint(q_wxyz=q, rates_radps=rates,
                                thrust=None if thrust is None else float(thrust), received_ns=t_ns)
        return True

    def setpoint_streaming(self, t_ns: int) -> bool:
        """PX4's offboard availability: a stream >= stream_warmup_s old whose last message is fresh."""
        if self._stream_start_ns is None or not self.setpoint_fresh(t_ns):
            return False
        return t_ns - self._stream_start_ns >= self.p.stream_warmup_s * 1e9

    # -- commands ------------------------------------------------------------------------
    def arm(self, t_ns: int, arm: bool, force: bool = False) -> CommandResult:
        """MAV_CMD_COMPONENT_ARM_DISARM. Disarming in the air needs force (21196)."""
        if not arm:
            st = self._last_state
            if self.armed and st is not None and not st.on_ground and not force:
                return CommandResult(False, "disarm refused: vehicle in the air")
            if self.armed:
                self.say("Disarmed by external command")
            self.armed = False
            return CommandResult(True)
        if self.armed:
            return CommandResult(True)
        refusal = self.arming_refusal(t_ns)
        if refusal is not None:
            return CommandResult(False, refusal)
        self.armed = True
        self.hold.reset()
        self._capture_hold()
        self.say("Armed by external command")
        return CommandResult(True)

    def arming_refusal(self, t_ns: int) -> str | None:
        """Why arming would be refused now (None: it would pass; SYS_STATUS's pre-arm bit)."""
        if self.mode.behaviour == "land":
            return f"arming refused in {self.mode.name}"
        if self.mode.name in self.p.stream_gated_modes and not self.setpoint_streaming(t_ns):
            return "arming refused: no offboard signal"
        return None

    def set_mode(self, t_ns: int, custom_mode: int) -> CommandResult:
        """Switch to the mode with this custom_mode (DO_SET_MODE / SET_MODE)."""
        mode = mode_by_custom(self.modes, int(custom_mode))
        if mode is None:
            reason = self.p.mode_refusal(int(custom_mode))
            if reason is not None:
                return CommandResult(False, reason)
            return CommandResult(False, f"unsupported custom_mode {custom_mode}", unsupported=True)
        if mode.name in self.p.stream_gated_modes and not self.setpoint_streaming(t_ns):
            warmup = self.p.stream_warmup_s
            return CommandResult(False, f"{mode.name} refused: no offboard setpoint within {self.timeout_s():g} s"
                                        + (f" or a stream shorter than {warmup:g} s" if warmup > 0 else ""))
        self.enter(mode)
        return CommandResult(True)

    def mode_named(self, name: str) -> FlightMode:
        """The personality's mode of this name (KeyError: not in its table)."""
        mode = mode_by_name(self.modes, name)
        if mode is None:
            raise KeyError(f"{self.personality} has no mode {name!r}")
        return mode

    def set_mode_by_name(self, t_ns: int, name: str) -> CommandResult:
        mode = mode_by_name(self.modes, name)
        if mode is None:
            return CommandResult(False, f"unknown mode {name!r}", unsupported=True)
        return self.set_mode(t_ns, mode.custom_mode)

    def takeoff(self, t_ns: int, height_m: float | None = None) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF: armed, climb height_m (None: the personality's take-off height
        parameter) over where the vehicle is, then loiter."""
        if not self.armed:
            return CommandResult(False, "takeoff refused: disarmed")
        if self.p.takeoff_mode is None:
            return CommandResult(False, "takeoff unsupported", unsupported=True)
        h = self.params[self.p.takeoff_alt_param] if height_m is None else height_m
        self.enter(self.mode_named(self.p.takeoff_mode))
        if self._hold_d is not None:
            self._hold_d -= h
        self.say(f"Takeoff to {h:g} m")
        return CommandResult(True)

    def land(self, t_ns: int) -> CommandResult:
        """MAV_CMD_NAV_LAND: switch to the personality's land mode."""
        return self.set_mode_by_name(t_ns, self.p.land_mode)

    def enter(self, mode: FlightMode) -> None:
        """Switch mode (no checks); clears a failsafe except an offboard loss outside attitude modes."""
        if mode.name != self.mode.name:
            self.say(f"mode {self.mode.name} -> {mode.name}")
        self.mode = mode
        if mode.behaviour == "attitude" or not self.failsafe.startswith("offboard"):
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
        """Run the failsafes and the mode's behaviour."""
        self._last_state = state
        self.p.check_loss(self, t_ns)
        self._check_landed(t_ns, state)
        if not self.armed:
            return ControlDemand(armed=False)
        b = self.mode.behaviour
        if b == "attitude":
            return self.p.offboard_demand(self, t_ns, state, dt_s)
        if b == "takeoff" and self._hold_d is not None and state.position_ned_m[2] <= self._hold_d + TAKEOFF_DONE_M:
            self.say("Takeoff complete")
            self.enter(self.mode_named(self.p.loiter_mode))
            b = self.mode.behaviour
        if state.on_ground and b not in ("land", "takeoff") or b == "stabilize":
            return self.level_idle()
        if b == "land":
            q, thr = self.hold.update(state, dt_s, self.hover_thrust, self._yaw_hold,
                                      target_ne=self._hold_ne, vd_sp=self.p.land_speed_mps(self))
        else:
            q, thr = self.hold.update(state, dt_s, self.hover_thrust, self._yaw_hold,
                                      target_ne=self._hold_ne if b in ("position", "takeoff") else None,
                                      target_d=self._hold_d)
        return ControlDemand(armed=True, q_sp=q, thrust_norm=thr, landed=state.on_ground)

    def level_idle(self, yaw_rad: float | None = None) -> ControlDemand:
        """Armed, level at the held (or given) heading, zero thrust (on the ground)."""
        return ControlDemand(armed=True, q_sp=level_with_yaw(self._yaw_hold if yaw_rad is None else yaw_rad),
                             thrust_norm=0.0)

    def _check_landed(self, t_ns: int, st: BodyState) -> None:
        """Auto-disarm after touchdown (PX4 COM_DISARM_LAND; ArduPilot in LAND)."""
        if not self.armed or not st.on_ground:
            self._landed_since_ns = None
            if not st.on_ground:
                self._airborne = True
            return
        delay = self.p.land_disarm_delay_s(self) if self._airborne else None
        if delay is None or delay < 0:
            return
        if self._landed_since_ns is None:
            self._landed_since_ns = t_ns
        elif t_ns - self._landed_since_ns >= delay * 1e9:
            self.armed = False
            self._airborne = False
            self.say("Landing detected, disarmed")

    # -- what the heartbeat says ------------------------------------------------------------
    def boot_ms(self, t_ns: int) -> int:
        return max(0, (t_ns - self.t_boot_ns) // 1_000_000)

    def setpoint_age_s(self, t_ns: int) -> float:
        return math.inf if self._last_sp_ns is None else (t_ns - self._last_sp_ns) / 1e9
