"""The bridge's decision cores without a node (time passed in): the offboard entry's states,
the parameter sync's read/set/echo/retry, the stream rule, the admission window and
frame_seq order, and the command refusals."""
from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mav

from bridge.admission import SetpointAdmission
from bridge.commands import MavCommand, VerbFacts, level_command, refusal
from bridge.config import AdmissionConfig, SetpointConfig
from bridge.let_scheduler import Applied
from bridge.offboard import OffboardEntry, OffboardResult
from bridge.param_sync import ParamRead, ParamSync, ParamWrite
from bridge.setpoint_map import SetpointMapper
from bridge.stream import SetpointStream, StreamInputs

MS = 1_000_000


# ---- offboard entry ---------------------------------------------------------------------------
def test_px4_offboard_entry_prestream_then_set_mode_then_the_reported_mode():
    e = OffboardEntry(prestream_s=1.2, confirm_timeout_s=3.0)
    assert e.start("req", "px4") is None and e.entering
    assert e.step(0, None, "POSCTL") is None                       # nothing streamed yet
    assert e.step(1199 * MS, 0, "POSCTL") is None                  # 1.199 s of stream
    cmd = e.step(1200 * MS, 0, "POSCTL")
    assert isinstance(cmd, MavCommand) and cmd.params[:3] == (1.0, 6.0, 0.0)   # DO_SET_MODE OFFBOARD
    assert e.step(1220 * MS, 0, "POSCTL") is None                  # sent once, waiting for the ACK
    assert e.on_ack(True, "mode OFFBOARD: MAV_RESULT_ACCEPTED", 1300 * MS) is None
    assert e.step(1320 * MS, 0, "POSCTL") is None                  # accepted, not yet reported
    done = e.step(2300 * MS, 0, "OFFBOARD")
    assert done == OffboardResult("req", True, "mode OFFBOARD: accepted and reported") and not e.entering


def test_offboard_entry_failures_refusals_and_cancel():
    e = OffboardEntry(prestream_s=1.2, confirm_timeout_s=3.0)
    assert e.start("a", "unknown") == OffboardResult("a", False, "no offboard mode for autopilot 'unknown'")
    assert e.start("b", "ardupilot") is None
    assert e.start("c", "ardupilot") == OffboardResult("c", False, "offboard entry already in progress")
    cmd = e.step(0, 0, "STABILIZE")                                # ArduPilot: no pre-stream
    assert isinstance(cmd, MavCommand) and cmd.params[:2] == (1.0, 20.0)     # GUIDED_NOGPS
    assert e.on_ack(False, "mode GUIDED_NOGPS: MAV_RESULT_DENIED", 10 * MS) == OffboardResult(
        "b", False, "mode GUIDED_NOGPS: MAV_RESULT_DENIED")
    assert e.start("d", "ardupilot") is None
    e.step(0, 0, "STABILIZE")
    e.on_ack(True, "ok", 0)
    assert e.step(2999 * MS, 0, "STABILIZE") is None
    assert e.step(3000 * MS, 0, "STABILIZE") == OffboardResult(
        "d", False, "mode GUIDED_NOGPS: accepted, but the autopilot still reports STABILIZE")
    assert e.start("f", "px4") is None
    assert e.cancel("failsafe stale_setpoint") == OffboardResult(
        "f", False, "offboard entry cancelled: failsafe stale_setpoint")
    assert e.cancel("again") is None and not e.entering


# ---- parameter sync ----------------------------------------------------------------------------
def test_param_sync_reads_hover_thrust_and_retries_then_gives_up():
    p = ParamSync(SetpointConfig(hover_thrust=0.5), "px4", timeout_s=1.0, retries=2)
    assert p.start(0) == [ParamRead("MPC_THR_HOVER")]
    assert p.due(999 * MS) == []
    assert p.due(1000 * MS) == [ParamRead("MPC_THR_HOVER")]          # try 2
    assert p.due(2000 * MS) == [ParamRead("MPC_THR_HOVER")]          # try 3
    assert p.due(3000 * MS) == [] and p.failed == ["MPC_THR_HOVER"]  # given up, 0.5 kept
    assert p.setpoint_config().hover_thrust == 0.5
    q = ParamSync(SetpointConfig(hover_thrust=0.5), "px4", timeout_s=1.0, retries=2)
    q.start(0)
    assert q.on_value("MPC_THR_HOVER", 0.97, 10 * MS) == []          # outside (0.05, 0.95): ignored
    assert q.setpoint_config().hover_thrust == 0.5
    q.start(20 * MS)
    q.on_value("MPC_THR_HOVER", 0.41, 30 * MS)
    assert q.setpoint_config().hover_thrust == 0.41 and q.due(10_000 * MS) == []
    assert q.on_value("SOMETHING_ELSE", 1.0, 40 * MS) == []


def test_param_sync_sets_guid_options_and_checks_the_echo():
    cfg = SetpointConfig(ardupilot_thrust="thrust", ardupilot_set_guid_options=True, hover_thrust_from_autopilot=False)
    p = ParamSync(cfg, "ardupilot", timeout_s=1.0, retries=2)
    assert p.start(0) == [ParamRead("GUID_OPTIONS"), ParamRead("ATC_ANGLE_BOOST")]
    out = p.on_value("GUID_OPTIONS", 1.0, 10 * MS)                    # bit 3 clear: set it, other bits kept
    assert out == [ParamWrite("GUID_OPTIONS", 9.0, mav.MAV_PARAM_TYPE_INT32)]
    assert p.on_value("GUID_OPTIONS", 1.0, 20 * MS) == [ParamWrite("GUID_OPTIONS", 9.0, mav.MAV_PARAM_TYPE_INT32)]
    assert p.on_value("GUID_OPTIONS", 1.0, 30 * MS) == []             # the echo never matches: give up
    assert p.failed == ["GUID_OPTIONS"] and p.blocked.startswith("pre-flight: GUID_OPTIONS = 1 ")  # refused
    ok = ParamSync(cfg, "ardupilot", timeout_s=1.0, retries=2)
    ok.start(0)
    ok.on_value("GUID_OPTIONS", 0.0, 10 * MS)
    assert ok.on_value("GUID_OPTIONS", 8.0, 20 * MS) == [] and ok.failed == []
    assert ok.blocked == ""


def test_param_sync_without_set_refuses_a_guid_options_that_disagrees():
    p = ParamSync(SetpointConfig(ardupilot_thrust="climb_rate", hover_thrust_from_autopilot=False), "ardupilot",
                  timeout_s=1.0, retries=0)
    p.start(0)
    assert p.blocked.startswith("pre-flight: GUID_OPTIONS not read yet")
    assert p.on_value("GUID_OPTIONS", 8.0, 0) == []                  # read only, never set
    assert "thrust field is a thrust, but ardupilot_thrust = 'climb_rate'" in p.blocked


# ---- the stream rule ----------------------------------------------------------------------------
def _inputs(**kw: object) -> StreamInputs:
    base: dict = dict(current=None, failsafe_since_ns=None, attitude_mode=False, entering=False, armed=False,
                      producer_alive=False)
    return StreamInputs(**{**base, **kw})


def test_stream_rule_in_order():
    cfg = SetpointConfig(hover_thrust=0.4)
    mapper, s = SetpointMapper(cfg), SetpointStream(level_hover_max_s=2.0)
    sp = mapper.map(0.1, 0.0, 0.0, yaw_rad=0.3)
    cur = Applied(value=sp, apply_at_ns=0, received_ns=0, applied_ns=0)
    assert s.choose(mapper, _inputs(), 0) is None                                     # 4. nothing
    assert s.choose(mapper, _inputs(current=cur), 0) is None                          # disarmed: not even it
    idle = s.choose(mapper, _inputs(entering=True, armed=True), 0)                    # 3. no producer
    assert idle is not None and idle.thrust == 0.0 and s.armed_since_ns == 0
    before = Applied(value=sp, apply_at_ns=0, received_ns=0, applied_ns=-1)
    old = s.choose(mapper, _inputs(current=before, attitude_mode=True, armed=True, producer_alive=True), 0)
    assert old is not None and old.thrust == 0.0                                      # applied before the arm
    assert s.choose(mapper, _inputs(current=cur, attitude_mode=True, armed=True, producer_alive=True), 0) == sp
    disarmed = s.choose(mapper, _inputs(entering=True, producer_alive=True), 0)
    assert disarmed is not None and disarmed.thrust == 0.0 and s.armed_since_ns is None
    s.choose(mapper, _inputs(current=cur, attitude_mode=True, armed=True, producer_alive=True), 0)   # flown
    fs = _inputs(current=cur, failsafe_since_ns=0, attitude_mode=True, armed=True)     # 1. failsafe
    level = s.choose(mapper, fs, 2000 * MS)
    assert level is not None and level.thrust == 0.4 and level.q_wxyz[1:3] == (0.0, 0.0) and level.yaw_rad == 0.3
    assert s.choose(mapper, _inputs(current=cur, attitude_mode=True, blocked="pre-flight: x"), 0) is None   # 0.
    assert s.choose(mapper, fs, 2001 * MS) is None                                    # bounded
    assert s.choose(mapper, _inputs(current=cur, failsafe_since_ns=0), 0) is None      # not in the attitude mode


def test_stream_since_restarts_after_a_gap():
    mapper, s = SetpointMapper(SetpointConfig()), SetpointStream(level_hover_max_s=2.0)
    assert s.tick(mapper, _inputs(entering=True), 20 * MS) is not None and s.since_ns == 20 * MS
    s.tick(mapper, _inputs(entering=True), 40 * MS)
    assert s.since_ns == 20 * MS
    assert s.tick(mapper, _inputs(), 60 * MS) is None and s.since_ns is None
    s.sent(70 * MS)
    assert s.since_ns == 70 * MS


# ---- admission ---------------------------------------------------------------------------------
def test_admission_window_edges_and_frame_seq_order():
    a = SetpointAdmission(AdmissionConfig(late_budget_s=0.05, max_contract_delta_s=0.1, margin_s=0.02))
    now = 1000 * MS
    assert a.admit(now - 50 * MS, 1, now) == ""                     # edges are inside
    assert a.admit(now + 120 * MS, 2, now) == ""
    assert a.admit(now - 51 * MS, 3, now).startswith("apply_at 51.0 ms in the past")
    assert a.admit(now + 121 * MS, 3, now).startswith("apply_at 121.0 ms ahead")
    assert a.admit(now, 2, now) == "frame_seq 2 after 2"
    assert a.admit(now, 1, now) == "frame_seq 1 after 2"
    assert (a.too_late, a.too_early, a.out_of_sequence, a.dropped) == (1, 1, 2, 4)
    assert a.admit(now, 3, now) == ""                               # a window drop did not consume seq 3
    a.reset()
    assert a.admit(now, 0, now) == ""                               # after a producer restart


def test_admission_rate_limit_is_a_token_bucket_of_burst_setpoints_at_max_rate():
    a = SetpointAdmission(AdmissionConfig(max_rate_hz=40.0, burst=4))   # one token per 25 ms
    now = 1000 * MS
    assert [a.admit(now, k, now) for k in range(4)] == [""] * 4      # the burst, back to back
    assert a.admit(now, 4, now).startswith("more than 40 setpoints/s")
    assert a.admit(now + 24 * MS, 4, now + 24 * MS) != ""            # not a whole period refilled yet
    assert a.admit(now + 25 * MS, 4, now + 25 * MS) == ""            # a rate-dropped seq is not consumed
    flood = [a.admit(now + 26 * MS + k * 2 * MS, 5 + k, now + 26 * MS + k * 2 * MS) for k in range(500)]
    assert flood.count("") == 39 and a.too_fast == 2 + 461           # 500 Hz: one per 25 ms refilled in 999 ms
    t = now + 2 * 1000 * MS
    assert [a.admit(t + k * 50 * MS, 1000 + k, t + k * 50 * MS) for k in range(20)] == [""] * 20   # the MPC's 20 Hz


def _facts(failsafe: str, armed: bool, producer_alive: bool, **kw: object) -> VerbFacts:
    base: dict = dict(personality="px4", failsafe=failsafe, armed=armed, attitude_mode=False,
                      producer_alive=producer_alive, producer="mpc")
    return VerbFacts(**{**base, **kw})


def test_refusals():
    assert refusal("arm", _facts("stale_setpoint", False, True)).startswith("arm refused: failsafe stale_setpoint")
    assert refusal("offboard", _facts("dead:mpc", False, True)).startswith("offboard refused: failsafe")
    assert refusal("offboard", _facts("", True, False)) == \
        "offboard refused: armed and the setpoint producer 'mpc' is not alive"
    assert refusal("offboard", _facts("", False, False)) == ""      # disarmed: idle stream, no lift
    assert refusal("disarm", _facts("stale_setpoint", True, False)) == ""
    assert refusal("land", _facts("stale_setpoint", True, False)) == ""
    assert refusal("arm", _facts("", False, True, blocked="pre-flight: GUID_OPTIONS = 8 ...")) == \
        "arm refused: pre-flight: GUID_OPTIONS = 8 ..."
    assert refusal("arm", _facts("", False, True, personality="")).startswith("no autopilot discovered yet")
    assert refusal("takeoff", _facts("", True, True, attitude_mode=True)) == ""
    assert refusal("start", _facts("", True, True)).startswith("start refused: needs the vehicle armed")


def test_level_is_a_board_level_calibration_refused_while_armed():
    mc = level_command()
    assert mc.command == mav.MAV_CMD_PREFLIGHT_CALIBRATION and mc.params == (0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0)
    assert refusal("level", _facts("", False, False)) == ""                # on the ground, even with a failsafe
    assert refusal("level", _facts("dead:mpc", False, False)) == ""
    assert refusal("level", _facts("", True, True)) == \
        "level refused: armed (level the vehicle on the ground, disarmed)"
    assert refusal("level", _facts("", False, True, personality="")).startswith("no autopilot discovered yet")
