"""The sensitivity study's report (sensitivity.py): per (trajectory, S, V, attitude lag) cell,
the best fixed-mode RMPC of that cell (by mean J_true) and each co-designed setting's J_true
against it, seed by seed, as a paired 95 % t-interval (paired.py); a table, and heat maps of
the mean difference over (S, V) per trajectory, lag and setting, * where significant."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from services.experiment.paired import Interval, by_seed, paired_interval
from services.experiment.sensitivity import SensitivityRun

Cell = tuple[str, float, float, float]     # trajectory, S, V, attitude lag scale


def cells(runs: list[SensitivityRun]) -> dict[Cell, dict[str, list[SensitivityRun]]]:
    """(trajectory, S, V, lag) -> setting label -> its flights (one per seed)."""
    out: dict[Cell, dict[str, list[SensitivityRun]]] = {}
    for r in runs:
        key = (r.trajectory, r.time_scale, r.volume_scale, r.attitude_lag_scale)
        out.setdefault(key, {}).setdefault(r.score.label, []).append(r)
    return out


def codesigned(runs: list[SensitivityRun]) -> list[str]:
    """The labels of the co-designed settings flown (every non-fixed one), in order of appearance."""
    return list(dict.fromkeys(r.score.label for r in runs if not r.score.label.startswith("fixed_rmpc")))


def _mean(rs: list[SensitivityRun], field: str) -> float:
    return float(np.mean([getattr(r.score, field) for r in rs]))


def best_baseline(settings: dict[str, list[SensitivityRun]]) -> tuple[str, float, float]:
    """(label, mean J_true, mean energy [J]) of the fixed-mode RMPC with the lowest J_true."""
    base = {k: v for k, v in settings.items() if k.startswith("fixed_rmpc")}
    label = min(base, key=lambda k: _mean(base[k], "j_true"))
    return label, _mean(base[label], "j_true"), _mean(base[label], "energy_j")


def versus(settings: dict[str, list[SensitivityRun]], label: str, base_label: str,
           field: str = "j_true") -> Interval:
    """`field` of setting `label` against `base_label`, paired by seed: value / ref - 1."""
    values = by_seed([r.score for lbl in (label, base_label) for r in settings[lbl]], field)
    return paired_interval(values[label], values[base_label])


def trouble(settings: dict[str, list[SensitivityRun]]) -> str:
    """Settings whose flights left X/U or used a fallback: 'label: v viol, f fb' (summed over seeds)."""
    parts = []
    for label, rs in sorted(settings.items()):
        v, f = sum(r.score.violations for r in rs), sum(r.score.fallbacks for r in rs)
        if v or f:
            short = label.replace("fixed_rmpc mode ", "m").replace("alpha=", "a")
            parts.append(f"{short}: {v} viol, {f} fb")
    return "; ".join(parts) or "none"


def main_mode(rs: list[SensitivityRun]) -> str:
    """The mode a setting spent most time in, with that fraction (mean over seeds): 'm3 1.00'."""
    frac = {m: float(np.mean([r.score.mode_fraction[m] for r in rs])) for m in rs[0].score.mode_fraction}
    m = max(frac, key=lambda mode: frac[mode])
    return f"m{m} {frac[m]:.2f}"


def markdown_table(runs: list[SensitivityRun]) -> str:
    labels = codesigned(runs)
    heads = [f"{lbl} ΔJ (95 % CI) / ΔE" for lbl in labels]
    lines = ["| trajectory | S | V | attitude lag | ref max speed (m/s) | best fixed | J_true | "
             + " | ".join(heads) + " | modes | outside W (%) | X/U violations, fallbacks |",
             "|---|---|---|---|---|---|---|" + "---|" * len(heads) + "---|---|---|"]
    order = sorted(cells(runs).items(), key=lambda c: (c[0][0], c[0][3], c[0][1], -c[0][2]))
    for (traj, s, v, lag), settings in order:
        base, j, e = best_baseline(settings)
        rel = [f"{versus(settings, lbl, base).text()} / {100 * (_mean(settings[lbl], 'energy_j') / e - 1):+.1f} %"
               for lbl in labels]
        out_w = 100 * float(np.mean([r.score.residual_outside for rs in settings.values() for r in rs]))
        lines.append(f"| {traj} | {s:g} | {v:g} | x{lag:g} | {settings[base][0].ref_max_speed_mps:.2f} | "
                     f"mode {base.split()[-1]} | {j:.3f} | " + " | ".join(rel) + " | "
                     + ", ".join(main_mode(settings[lbl]) for lbl in labels)
                     + f" | {out_w:.0f} | {trouble(settings)} |")
    return "\n".join(lines)


def plot_heatmaps(runs: list[SensitivityRun], path: Path) -> None:
    """One panel per (trajectory, lag) row and co-designed setting column: the mean paired
    J_true difference to the cell's best fixed mode [%] over S (x) and V (y); blue = co-design
    better; '*' = the 95 % interval excludes 0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_cell = cells(runs)
    labels = codesigned(runs)
    rows = sorted({(c[0], c[3]) for c in by_cell})
    ss = sorted({c[1] for c in by_cell})
    vs = sorted({c[2] for c in by_cell}, reverse=True)
    fig, axes = plt.subplots(len(rows), len(labels), figsize=(max(3.4 * len(labels), 7.0), 2.6 * len(rows) + 0.6),
                             squeeze=False)
    lim = 10.0
    for r, (traj, lag) in enumerate(rows):
        for c, lbl in enumerate(labels):
            ax = axes[r][c]
            grid = np.full((len(vs), len(ss)), np.nan)
            for (t, s, v, g), settings in by_cell.items():
                if (t, g) != (traj, lag) or lbl not in settings:
                    continue
                iv = versus(settings, lbl, best_baseline(settings)[0])
                y, x = vs.index(v), ss.index(s)
                grid[y, x] = iv.mean_pct
                ax.text(x, y, f"{iv.mean_pct:+.1f}{'*' if iv.significant else ''}", ha="center", va="center",
                        fontsize=8, color="white" if abs(iv.mean_pct) > 0.6 * lim else "black")
            ax.imshow(grid, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto")
            ax.set_xticks(range(len(ss)), [f"{s:g}" for s in ss])
            ax.set_yticks(range(len(vs)), [f"{v:g}" for v in vs])
            ax.set_title(f"{traj}, lag x{lag:g}: {lbl}", fontsize=8)
            if r == len(rows) - 1:
                ax.set_xlabel("time scale S")
            if c == 0:
                ax.set_ylabel("volume scale V")
    fig.suptitle("J_true vs the best fixed mode of each cell [%]\n(blue: co-design better; "
                 "* the paired 95 % interval excludes 0)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
