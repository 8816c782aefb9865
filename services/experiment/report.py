"""The experiment report: the table of J_true and estimator energy per setting, the
fraction of time in each mode (the report's Tables II-V), and plots like its Figs. 12-16."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from services.experiment.metrics import FlightScore
from services.experiment.paired import comparisons, sample_std


def aggregate(scores: list[FlightScore]) -> dict[tuple[str, str], dict]:
    """Mean over seeds per (trajectory, setting label); j_std the sample std (ddof = 1)."""
    groups: dict[tuple[str, str], list[FlightScore]] = {}
    for s in scores:
        groups.setdefault((s.trajectory, s.label), []).append(s)
    out = {}
    for key, ss in groups.items():
        modes = sorted(ss[0].mode_fraction)
        out[key] = {
            "j_true": float(np.mean([s.j_true for s in ss])),
            "j_std": sample_std([s.j_true for s in ss]),
            "energy_j": float(np.mean([s.energy_j for s in ss])),
            "rms_pos_m": float(np.mean([s.rms_pos_m for s in ss])),
            "max_pos_m": float(max(s.max_pos_m for s in ss)),
            "violations": int(sum(s.violations for s in ss)),
            "fallbacks": int(sum(s.fallbacks for s in ss)),
            "late": int(sum(s.late for s in ss)),
            "vo": any(s.estimator == "vo" for s in ss),
            "late_scored": int(sum(s.late_scored for s in ss)),
            "deadline_missed": int(sum(s.deadline_missed for s in ss)),
            "vo_degraded": int(sum(s.vo_degraded for s in ss)),
            "vo_lost": int(sum(s.vo_lost for s in ss)),
            "vo_compute_p50_ms": float(np.mean([s.vo_compute_p50_ms for s in ss])),
            "residual_outside": float(np.mean([s.residual_outside for s in ss])),
            "w_hat_outside": float(np.mean([s.w_hat_outside for s in ss])),
            "flights": len(ss),
            "modes": {m: float(np.mean([s.mode_fraction[m] for s in ss])) for m in modes},
        }
    return out


#: extra columns of flights with the real VO: (heading, aggregate key, format)
VO_COLUMNS = (("deadline miss", "deadline_missed", "{}"), ("late setpoints", "late_scored", "{}"),
              ("VO degraded", "vo_degraded", "{}"), ("VO lost", "vo_lost", "{}"),
              ("VO p50 (ms)", "vo_compute_p50_ms", "{:.2f}"))


def markdown_table(agg: dict[tuple[str, str], dict], trajectory: str,
                   scores: list[FlightScore] | None = None) -> str:
    """One trajectory's table; with ``scores``, the paired 95 % t-intervals (paired.py) on
    the relative J_true difference to the best fixed mode and to the fixed modes'
    equal-energy frontier (* = significant). Flights with the real VO get VO_COLUMNS
    (counts summed over seeds, scored frames only)."""
    rows = [(label, v) for (traj, label), v in agg.items() if traj == trajectory]
    if not rows:
        return ""
    cmp = comparisons([s for s in scores or [] if s.trajectory == trajectory])
    vo = [c for c in VO_COLUMNS if any(v.get("vo") for _, v in rows)]
    modes = sorted(rows[0][1]["modes"])
    head = ("| setting | J_true | s | vs best fixed (95 % CI) | vs equal-energy frontier | energy (J) | "
            "rms err (m) | max err (m) | " + " | ".join(f"mode {m}" for m in modes)
            + " | X/U viol. | fallbacks | outside W (%) | outside W_hat (%) |"
            + "".join(f" {h} |" for h, _, _ in vo))
    lines = [f"### {trajectory}", "", head, "|" + "---|" * (12 + len(modes) + len(vo))]
    for label, v in sorted(rows, key=lambda r: r[0]):
        best, front = (c.text() for c in cmp[label]) if label in cmp else ("", "")
        lines.append(f"| {label} | {v['j_true']:.3f} | {v['j_std']:.3f} | {best} | {front} | {v['energy_j']:.2f} | "
                     f"{v['rms_pos_m']:.3f} | {v['max_pos_m']:.3f} | "
                     + " | ".join(f"{v['modes'][m]:.2f}" for m in modes)
                     + f" | {v['violations']} | {v['fallbacks']} | {100 * v['residual_outside']:.1f} | "
                     f"{100 * v['w_hat_outside']:.1f} |"
                     + "".join(f" {fmt.format(v[key])} |" for _, key, fmt in vo))
    n = max((v["flights"] for _, v in rows), default=0)
    lines += ["", f"s: sample std (ddof = 1) over {n} seeds; intervals: paired by seed, Student t; "
              "* = the 95 % interval excludes 0. Outside W / W_hat: mean share of steps whose model "
              "residual on the true state / on the MPC's estimate left the design's set "
              "(disturbance_check.py; Theorem V.1 is claimed only when both are <= 1 %)."]
    return "\n".join(lines)


def plot_performance(agg: dict[tuple[str, str], dict], trajectory: str, path: Path) -> None:
    """J_true against estimator energy per setting (the report's Figs. 12-13): all settings
    on a log scale, and beside it the delay-aware controllers alone on a linear scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    colours = {"fixed_rmpc": "tab:gray", "classical": "black", "rampc": "tab:blue",
               "sampc": "tab:orange", "error_aware": "tab:green"}
    for ax, keep, scale in ((axes[0], lambda k: True, "log"), (axes[1], lambda k: k != "classical", "linear")):
        for (traj, label), v in agg.items():
            kind = label.split()[0]
            if traj != trajectory or not keep(kind):
                continue
            ax.errorbar(v["energy_j"], v["j_true"], yerr=v["j_std"], fmt="o", color=colours.get(kind, "tab:red"))
            ax.annotate(label, (v["energy_j"], v["j_true"]), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlabel("estimator energy over the flight [J]")
        ax.set_ylabel(f"J_true (eq. 8), {scale} scale")
        ax.set_yscale(scale)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{trajectory}: every setting")
    axes[1].set_title(f"{trajectory}: delay-aware controllers")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_flight(log_arrays: dict[str, np.ndarray], title: str, path: Path) -> None:
    """Reference vs true position per axis, and the mode and tracking cost over time
    (the report's Figs. 14-16)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log_arrays["t_s"]
    fig, axes = plt.subplots(5, 1, figsize=(8, 10), sharex=True)
    for i, name in enumerate(("north [m]", "east [m]", "altitude [m]")):
        sign = -1.0 if i == 2 else 1.0
        axes[i].plot(t, sign * log_arrays["x_ref"][:, i], "r--", label="reference")
        axes[i].plot(t, sign * log_arrays["x_true"][:, i], "b", label="true")
        axes[i].set_ylabel(name)
    axes[0].legend(fontsize=8)
    axes[3].step(t, log_arrays["mode"], where="post")
    axes[3].set_ylabel("mode")
    axes[4].plot(t, log_arrays["tracking_cost"])
    axes[4].set_ylabel("tracking cost")
    axes[4].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
