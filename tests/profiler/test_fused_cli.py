"""`contractflight profile fused` end to end: real lockstep flights of the injected stack, one
short random reference per mode, a profile written whose fused contracts the MPC designs with."""
from __future__ import annotations

import msgspec
import pytest

from schemas.profile import load_profile
from services.mpc.config import load_mpc_config
from services.mpc.controller import load_design
from services.profiler.fused_cli import main


@pytest.mark.slow  # 4 lockstep flights and a set design from scratch (~40 s idle)
def test_profile_fused_writes_contracts_the_mpc_builds_its_sets_from(tmp_path, capsys):
    out = tmp_path / "paper-fused.toml"
    args = ["--flights", "1", "--duration", "4", "--workers", "1", "--quiet",
            "--workdir", str(tmp_path / "refs"), "--out", str(out)]
    assert main(args) == 0
    profile = load_profile(out)
    shipped = load_profile("deploy/profiles/paper-odroid-svo.toml")
    for mode, ref in zip(profile.modes, shipped.modes, strict=True):
        assert mode.fused is not None and mode.fused.steps > 50
        assert (mode.delta_s, mode.epsilon_m) == (ref.delta_s, ref.epsilon_m)   # the rest is the stack's profile
        assert all(0.0 < e < 0.2 for e in mode.fused.epsilon_m)                  # centimetres, as flown
    assert "1 closed-loop lockstep flights per mode" in profile.fused_measurement
    cfg = load_mpc_config("deploy/mpc.toml")
    design = load_design(profile, msgspec.structs.replace(cfg, cache_dir=""), "robust")
    assert len(design.modes) == len(profile.usable_modes())
    assert main(args) == 2                                                        # never overwritten
    assert "give --force" in capsys.readouterr().err
