"""The sensitivity study's report (sensitivity.py): one table row per (trajectory, S, V)
cell against the best fixed-mode RMPC of that cell, and the plot of RAMPC's relative
J_true against the time scale."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from services.experiment.sensitivity import CODESIGN, SensitivityRun

Cell = tuple[str, float, float]


def cells(runs: list[SensitivityRun]) -> dict[Cell, dict[str, list[SensitivityRun]]]:
    """(trajectory, S, V) -> setting label -> its flights (one per seed)."""
    out: dict[Cell, dict[str, list[SensitivityRun]]] = {}
    for r in runs:
        out.setdefault((r.trajectory, r.time_scale, r.volume_scale), {}).setdefault(r.score.label, []).append(r)
    return out


def _mean(rs: list[SensitivityRun], field: str) -> float:
    return float(np.mean([getattr(r.score, field) for r in rs]))


def best_baseline(settings: dict[str, list[SensitivityRun]]) -> tuple[str, float, float]:
    """(label, mean J_true, mean energy [J]) of the fixed-mode RMPC with the lowest J_true."""
    base = {k: v for k, v in settings.items() if k.startswith("fixed_rmpc")}
    label = min(base, key=lambda k: _mean(base[k], "j_true"))
    return label, _mean(base[label], "j_true"), _mean(base[label], "energy_j")


def relative(settings: dict[str, list[SensitivityRun]], label: str, ref: float, field: str) -> float:
    """Mean `field` of setting `label` relative to ref: value / ref - 1."""
    return _mean(settings[label], field) / ref - 1.0


def trouble(settings: dict[str, list[SensitivityRun]]) -> str:
    """Settings whose flights left X/U or used a fallback: 'label: v viol, f fb' (summed over seeds)."""
    parts = []
    for label, rs in sorted(settings.items()):
        v, f = sum(r.score.violations for r in rs), sum(r.score.fallbacks for r in rs)
        if v or f:
            short = label.replace("fixed_rmpc mode ", "m").replace("alpha=", "a")
            parts.append(f"{short}: {v} viol, {f} fb")
    return "; ".join(parts) or "none"


def per_seed(settings: dict[str, list[SensitivityRun]], label: str, base_label: str) -> str:
    """J_true of `label` relative to `base_label`, seed by seed: '+1.2 / +0.8 %'."""
    base = {r.score.seed: r.score.j_true for r in settings[base_label]}
    rel = [100 * (r.score.j_true / base[r.score.seed] - 1) for r in sorted(settings[label], key=lambda r: r.score.seed)]
    return " / ".join(f"{x:+.1f}" for x in rel) + " %"


def main_mode(rs: list[SensitivityRun]) -> str:
    """The mode a setting spent most time in, with that fraction (mean over seeds): 'm3 1.00'."""
    frac = {m: float(np.mean([r.score.mode_fraction[m] for r in rs])) for m in rs[0].score.mode_fraction}
    m = max(frac, key=lambda mode: frac[mode])
    return f"m{m} {frac[m]:.2f}"


def markdown_table(runs: list[SensitivityRun]) -> str:
    heads = [f"{s.label} ΔJ / ΔE" for s in CODESIGN]
    lines = ["| trajectory | S | V | ref max speed (m/s) | best baseline | J_true | "
             + " | ".join(heads) + f" | {CODESIGN[0].label} ΔJ per seed | {CODESIGN[0].label} mode "
             "| X/U violations, fallbacks |",
             "|---|---|---|---|---|---|" + "---|" * len(heads) + "---|---|---|"]
    for (traj, s, v), settings in sorted(cells(runs).items(), key=lambda c: (c[0][0], c[0][1], -c[0][2])):
        label, j, e = best_baseline(settings)
        speed = settings[label][0].ref_max_speed_mps
        rel = [f"{100 * relative(settings, c.label, j, 'j_true'):+.1f} % / "
               f"{100 * relative(settings, c.label, e, 'energy_j'):+.1f} %" for c in CODESIGN]
        lines.append(f"| {traj} | {s:g} | {v:g} | {speed:.2f} | mode {label.split()[-1]} | {j:.3f} | "
                     + " | ".join(rel) + f" | {per_seed(settings, CODESIGN[0].label, label)} | "
                     f"{main_mode(settings[CODESIGN[0].label])} | {trouble(settings)} |")
    return "\n".join(lines)


def plot_relative(runs: list[SensitivityRun], path: Path) -> None:
    """RAMPC(alpha = 0) J_true relative to the best baseline vs S, one line per (trajectory, V)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines: dict[tuple[str, float], list[tuple[float, float]]] = {}
    label = CODESIGN[0].label
    for (traj, s, v), settings in cells(runs).items():
        _, j, _ = best_baseline(settings)
        lines.setdefault((traj, v), []).append((s, 100 * relative(settings, label, j, "j_true")))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for (traj, v), pts in sorted(lines.items()):
        pts.sort()
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-" if v == 1.0 else "s--",
                color="tab:blue" if traj == "hourglass" else "tab:red", alpha=1.0 if v == 1.0 else 0.7,
                label=f"{traj}, V = {v:g}")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_xlabel("time scale S (reference flown S times faster)")
    ax.set_ylabel(f"{label}: J_true vs best fixed mode [%]")
    ax.set_title("When does co-design pay? (below 0: RAMPC beats every fixed mode)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
