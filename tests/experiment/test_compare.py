"""`experiment compare` (services/experiment/compare.py) on two grids of known scores: the rows
both grids flew, the paired interval of OTHER against BASE, and clear refusals."""
from __future__ import annotations

import msgspec
import pytest

from services.experiment.compare import compare_table, main
from services.experiment.metrics import FlightScore


def score(label: str, seed: int, j: float, outside: float = 0.0) -> FlightScore:
    return FlightScore(label=label, trajectory="hourglass", seed=seed, steps=10, duration_s=0.5, j_true=j,
                       energy_j=1.0, mode_fraction={0: 1.0, 3: 0.0}, rms_pos_m=0.0, max_pos_m=0.0, violations=0,
                       fallbacks=seed, infeasible=0, late=0, mean_solve_ms=0.0, w_hat_outside=outside)


def test_rows_are_the_common_settings_paired_by_seed():
    base = [score("rampc alpha=0.01", s, 1.0 + 0.1 * s) for s in range(3)] + [score("only base", 0, 1.0)]
    other = [score("rampc alpha=0.01", s, 0.9 * (1.0 + 0.1 * s), outside=0.25) for s in range(3)]
    lines = compare_table(base, other, ("old", "new")).splitlines()
    assert lines[0].startswith("| trajectory | setting | J_true old | J_true new | new vs old (95 % CI)")
    assert len(lines) == 3 and "only base" not in lines[2]
    row = lines[2].split(" | ")
    assert row[4] == "-10.0 ± 0.0 %*"                  # 10 % better on every seed: significant
    assert row[6] == "0.0 -> 25.0" and row[7] == "3 / 3" and row[8].startswith("1.00/0.00")


def test_grids_without_common_settings_and_bad_files_are_refused(tmp_path, capsys):
    a, b, bad = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "bad.json"
    a.write_bytes(msgspec.json.encode([score("x", 0, 1.0)]))
    b.write_bytes(msgspec.json.encode([score("y", 0, 1.0)]))
    bad.write_text("{not json")
    assert main([str(a), str(b)]) == 2
    assert "no (trajectory, setting) in common" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="bad.json: not a scores file"):
        main([str(a), str(bad)])
