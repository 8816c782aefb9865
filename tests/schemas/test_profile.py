"""The contract profile file (DESIGN.md §5): the paper profile loads; bad files are
refused with an error naming the field and its value."""
from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from schemas.profile import ProfileError, dump_profile, load_profile, profile_from_dict, save_profile
from schemas.stack import StackError, load_stack

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "deploy" / "profiles" / "paper-odroid-svo.toml"


def paper_dict() -> dict:
    return tomllib.loads(PAPER.read_text())


def test_paper_profile_carries_table_one():
    p = load_profile(PAPER)
    assert [m.knobs.n_corners for m in p.modes] == [50, 100, 150, 200]
    assert [m.delta_s for m in p.modes] == [0.024, 0.030, 0.034, 0.038]
    assert [m.epsilon_m for m in p.modes] == [0.054, 0.049, 0.041, 0.035]
    assert [m.power_w for m in p.modes] == [0.778, 0.862, 0.870, 0.951]
    assert p.modes[2].sigma_m == (0.019, 0.024, 0.030)
    assert "velocity" in p.assumptions


def test_profile_saves_and_loads_back(tmp_path):
    p = load_profile(PAPER)
    save_profile(p, tmp_path / "p.toml")
    assert load_profile(tmp_path / "p.toml") == p


def test_negative_delay_is_refused_naming_field_and_value(tmp_path):
    d = paper_dict()
    d["modes"][1]["delta_s"] = -0.03
    with pytest.raises(ProfileError, match=r"modes\[1\]\.delta_s = -0\.03"):
        profile_from_dict(d)


def test_missing_field_is_refused_naming_it(tmp_path):
    text = PAPER.read_text().replace("epsilon_m = 0.041\n", "")
    f = tmp_path / "missing.toml"
    f.write_text(text)
    with pytest.raises(ProfileError, match=r"missing.toml: modes\[2\].*epsilon_m"):
        load_profile(f)


def test_delay_not_below_frame_period_is_refused():
    d = paper_dict()
    d["modes"][3]["delta_s"] = 0.06
    with pytest.raises(ProfileError, match=r"modes\[3\]\.delta_s: 0\.06 s is not below"):
        profile_from_dict(d)


def test_duplicate_mode_and_unknown_field_are_refused():
    d = paper_dict()
    d["modes"][1]["id"] = 0
    with pytest.raises(ProfileError, match=r"modes\[1\]\.id: duplicate"):
        profile_from_dict(d)
    d = paper_dict()
    d["modes"][0]["deltaa_s"] = 1
    with pytest.raises(ProfileError, match="deltaa_s"):
        profile_from_dict(d)


def test_broken_toml_and_missing_file_are_clear_errors(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("name = [unclosed")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_profile(f)
    with pytest.raises(ProfileError, match="no such profile"):
        load_profile(tmp_path / "nope.toml")


def test_dump_is_valid_toml():
    assert tomllib.loads(dump_profile(load_profile(PAPER)))["name"] == "paper-odroid-svo"


def test_stack_file_errors_name_the_field(tmp_path):
    f = tmp_path / "stack.toml"
    f.write_text('vehicle = "v 1"\n')
    with pytest.raises(StackError, match=r"vehicle = 'v 1'"):
        load_stack(f)
    f.write_text('[zenoh]\nmode = "mesh"\n')
    with pytest.raises(StackError, match=r"zenoh.mode = 'mesh'"):
        load_stack(f)
