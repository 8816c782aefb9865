"""bridge/mode_watch.py: a mode change out of the attitude mode that the bridge did not ask for
(ArduCopter's boot-time reset GUIDED_NOGPS -> STABILIZE) is noted and counted; one it asked for
(land, hold, the safe mode), or one between other modes, is not."""
from __future__ import annotations

from bridge.mode_watch import ModeWatch

ATTITUDE = frozenset({"GUIDED_NOGPS"})


def test_a_reset_out_of_the_attitude_mode_that_was_not_asked_for_is_noted():
    w = ModeWatch()
    w.requested("GUIDED_NOGPS")
    assert w.on_mode("STABILIZE", "GUIDED_NOGPS", ATTITUDE) == ""      # what the offboard entry asked for
    note = w.on_mode("GUIDED_NOGPS", "STABILIZE", ATTITUDE)           # the boot-time reset
    assert "GUIDED_NOGPS -> STABILIZE" in note and "not asked for" in note and "offboard" in note
    assert w.unrequested == 1


def test_a_mode_the_bridge_asked_for_or_a_change_between_other_modes_is_not_noted():
    w = ModeWatch()
    w.requested("GUIDED_NOGPS")
    w.on_mode("STABILIZE", "GUIDED_NOGPS", ATTITUDE)
    w.requested("LAND")                                               # land / the failsafe's safe mode
    assert w.on_mode("GUIDED_NOGPS", "LAND", ATTITUDE) == ""
    assert w.on_mode("LAND", "STABILIZE", ATTITUDE) == ""             # not out of the attitude mode
    assert w.on_mode("STABILIZE", "STABILIZE", ATTITUDE) == "" and w.on_mode("", "GUIDED_NOGPS", ATTITUDE) == ""
    assert w.unrequested == 0


def test_the_note_stays_until_the_bridge_asks_for_a_mode_again():
    w = ModeWatch()
    w.requested("GUIDED_NOGPS")
    w.on_mode("STABILIZE", "GUIDED_NOGPS", ATTITUDE)
    w.on_mode("GUIDED_NOGPS", "STABILIZE", ATTITUDE)
    assert "not asked for" in w.note            # kept for fcu/status over the autopilot's later texts
    w.requested("GUIDED_NOGPS")                 # `offboard` again
    assert w.note == ""
