"""The sensitivity report (services/experiment/sensitivity_report.py) on a study of known
scores: per cell the best fixed mode, the co-designed setting's paired interval against it
(significant only when the seeds agree), the table's rows and the heat-map file."""
from __future__ import annotations

import pytest

from services.experiment.metrics import FlightScore
from services.experiment.sensitivity import SensitivityRun
from services.experiment.sensitivity_report import best_baseline, cells, markdown_table, plot_heatmaps, versus


def run(label: str, seed: int, j: float, s: float = 1.0, lag: float = 1.0) -> SensitivityRun:
    score = FlightScore(label=label, trajectory="hourglass", seed=seed, steps=10, duration_s=0.5, j_true=j,
                        energy_j=1.0, mode_fraction={0: 1.0}, rms_pos_m=0.0, max_pos_m=0.0, violations=0,
                        fallbacks=0, infeasible=0, late=0, mean_solve_ms=0.0, residual_outside=0.25)
    return SensitivityRun(trajectory="hourglass", time_scale=s, volume_scale=1.0, ref_max_speed_mps=1.0,
                          score=score, attitude_lag_scale=lag)


@pytest.fixture
def study() -> list[SensitivityRun]:
    runs = []
    for seed in range(4):
        runs += [run("fixed_rmpc mode 0", seed, 1.0 + 0.01 * seed), run("fixed_rmpc mode 3", seed, 1.2),
                 run("rampc alpha=0.01", seed, 0.9 * (1.0 + 0.01 * seed))]              # -10 % every seed
        runs += [run("fixed_rmpc mode 0", seed, 2.0, s=1.5), run("fixed_rmpc mode 3", seed, 2.2, s=1.5),
                 run("rampc alpha=0.01", seed, (1.9, 2.1, 1.95, 2.05)[seed], s=1.5)]   # +-5 %: no verdict
    return runs


def test_paired_intervals_against_each_cells_best_fixed_mode(study):
    by_cell = cells(study)
    slow, fast = by_cell[("hourglass", 1.0, 1.0, 1.0)], by_cell[("hourglass", 1.5, 1.0, 1.0)]
    assert best_baseline(slow)[0] == best_baseline(fast)[0] == "fixed_rmpc mode 0"
    iv = versus(slow, "rampc alpha=0.01", "fixed_rmpc mode 0")
    assert iv.mean_pct == pytest.approx(-10.0) and iv.half_pct == pytest.approx(0.0, abs=1e-9)
    assert iv.significant
    iv_fast = versus(fast, "rampc alpha=0.01", "fixed_rmpc mode 0")
    assert iv_fast.mean_pct == pytest.approx(0.0, abs=1e-12) and not iv_fast.significant


def test_table_and_heat_maps(study, tmp_path):
    table = markdown_table(study)
    rows = [ln for ln in table.splitlines() if ln.startswith("| hourglass")]
    assert len(rows) == 2
    assert "-10.0 ± 0.0 %*" in rows[0] and "| 25 |" in rows[0]
    plot_heatmaps(study, tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 5000
