"""schemas.mavlink_protocol: the mode tables agree with pymavlink, the wire numbers are
PX4's / ArduCopter's, the signing key rule and its errors."""
from __future__ import annotations

import hashlib

import pytest
from pymavlink import mavutil

from schemas import mavlink_protocol as mp


def test_px4_custom_mode_packs_main_and_sub_as_px4_custom_mode_h() -> None:
    assert mp.px4_custom_mode(6) == 6 << 16
    assert mp.px4_custom_mode(4, 6) == 4 << 16 | 6 << 24
    assert mp.px4_split(mp.px4_custom_mode(4, 3)) == (4, 3)


def test_px4_names_round_trip_and_agree_with_pymavlink_interpretation() -> None:
    for name, (main, sub) in mp.PX4_MODES.items():
        custom = mp.px4_custom_mode(main, sub)
        assert mp.mode_name("px4", custom) == name
        assert mp.custom_mode("px4", name) == custom
        if name != "AUTO.READY":  # the one mode pymavlink does not know
            assert mavutil.interpret_px4_mode(0, custom) == name.removeprefix("AUTO.")


def test_px4_table_holds_the_modes_the_stack_uses() -> None:
    assert mp.PX4_MODES["OFFBOARD"] == (6, 0)
    assert mp.PX4_MODES["AUTO.LAND"] == (4, 6)
    assert mp.PX4_MODES["AUTO.LOITER"] == (4, 3)
    assert mp.PX4_MODES["AUTO.READY"] == (4, 1)
    assert mp.PX4_MODES["POSCTL"] == (3, 0)
    assert mp.PX4_MODES["ALTCTL"] == (2, 0)


def test_px4_sub_mode_outside_auto_names_the_main_mode_and_unknown_auto_sub_is_custom() -> None:
    assert mp.mode_name("px4", mp.px4_custom_mode(3, 1)) == "POSCTL"   # POSCTL_ORBIT
    assert mp.mode_name("px4", mp.px4_custom_mode(4, 99)) == f"custom:{mp.px4_custom_mode(4, 99)}"


def test_arducopter_numbers_are_pymavlinks() -> None:
    for number, name in mavutil.mode_mapping_acm.items():
        assert mp.mode_name("ardupilot", number) == name
        assert mp.custom_mode("ardupilot", name) == number
    assert mp.ARDUCOPTER_MODES["GUIDED_NOGPS"] == 20
    assert mp.ARDUCOPTER_MODES["LAND"] == 9
    assert mp.mode_name("ardupilot", 250) == "custom:250"


def test_set_mode_params_and_unknowns() -> None:
    assert mp.set_mode_params("px4", "OFFBOARD") == (1.0, 6.0, 0.0)
    assert mp.set_mode_params("px4", "AUTO.LAND") == (1.0, 4.0, 6.0)
    assert mp.set_mode_params("ardupilot", "GUIDED_NOGPS") == (1.0, 20.0, 0.0)
    with pytest.raises(KeyError):
        mp.set_mode_params("px4", "NOPE")
    with pytest.raises(KeyError):
        mp.set_mode_params("unknown", "OFFBOARD")
    with pytest.raises(KeyError):
        mp.custom_mode("unknown", "OFFBOARD")


def test_offboard_modes_are_attitude_modes() -> None:
    for personality, mode in mp.OFFBOARD_MODE.items():
        assert mode in mp.ATTITUDE_MODES[personality]
        mp.custom_mode(personality, mode)  # exists in the table


def test_type_mask_bits_and_guid_options() -> None:
    assert mp.TYPE_MASK_ATTITUDE_THRUST == 0b111
    assert mp.TYPEMASK_THRUST_BODY_SET == 1 << 5
    assert mp.TYPEMASK_THROTTLE_IGNORE == 1 << 6 and mp.TYPEMASK_ATTITUDE_IGNORE == 1 << 7
    assert mp.GUID_OPTIONS_THRUST_BIT == 8
    assert mp.guid_options_with_thrust(0b0001, True) == 0b1001
    assert mp.guid_options_with_thrust(0b1001, False) == 0b0001
    assert mp.guid_options_with_thrust(0b1000, True) == 0b1000
    assert mp.HOVER_THRUST_PARAM == {"px4": "MPC_THR_HOVER", "ardupilot": "MOT_THST_HOVER"}


def test_personality_of_heartbeat_autopilot() -> None:
    assert mp.personality_of(12) == "px4"
    assert mp.personality_of(3) == "ardupilot"
    assert mp.personality_of(8) == "unknown"


def test_signing_key_hex_passphrase_and_file(tmp_path) -> None:
    assert mp.signing_key("ab" * 32) == bytes.fromhex("ab" * 32)
    assert mp.signing_key("  " + "AB" * 32 + "\n") == bytes.fromhex("ab" * 32)
    assert mp.signing_key("contractflight-test-key") == hashlib.sha256(b"contractflight-test-key").digest()
    f = tmp_path / "key"
    f.write_text("cd" * 32 + "\n")
    assert mp.signing_key(path=str(f)) == bytes.fromhex("cd" * 32)


def test_signing_key_errors_name_the_problem(tmp_path) -> None:
    with pytest.raises(mp.SigningKeyError, match="empty"):
        mp.signing_key("   ")
    with pytest.raises(mp.SigningKeyError, match="62 hex digits"):
        mp.signing_key("ab" * 31)
    with pytest.raises(mp.SigningKeyError, match="missing"):
        mp.signing_key(path=str(tmp_path / "missing"))
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(mp.SigningKeyError, match="file .*empty"):
        mp.signing_key(path=str(tmp_path / "empty"))
    with pytest.raises(mp.SigningKeyError, match="not both"):
        mp.signing_key("ab" * 32, path=str(tmp_path / "empty"))
