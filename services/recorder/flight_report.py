"""The flight in a recording, as the report's Figs. 14-16 draw it (reference against
position, mode over time, tracking cost) plus the setpoint timing, and its summary.

The scored frames are those the MPC flew on the reference (services/experiment/recorder.py
reads them from the recorded topics exactly as it does from a live stack); the reference
and the cost weights are the MPC config recorded with the flight (metadata
``config/mpc``), or one given.
"""
from __future__ import annotations

import bisect
import logging
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from schemas.messages import AttitudeSetpoint, VehicleStatus
from schemas.topics import topic_for
from services.recorder.mcap_reader import RecordingInfo, read_recording, recording_info
from services.recorder.stack_metadata import mpc_config_of

log = logging.getLogger(__name__)


class SetpointTiming(msgspec.Struct, kw_only=True):
    """Setpoints of the flight. lead_ms: apply_at_ns - stamp_ns (the LET delay delta_k);
    latency_ms: arrival at the recorder - stamp_ns (must stay below lead for the bridge to
    apply it on time); interval_ms: between arrivals. Each (min, mean, max) [ms]."""

    count: int
    lead_ms: tuple[float, float, float]
    latency_ms: tuple[float, float, float]
    interval_ms: tuple[float, float, float]
    late_at_recorder: int
    late_at_bridge: int


class FlightSummary(msgspec.Struct, kw_only=True):
    """What ``contractflight report --json`` prints. rms/max_pos_m: true position against the
    reference over the scored frames [m]; mode_fraction: share of frames per mode id."""

    file: str
    truncated: bool
    duration_s: float
    messages: int
    channels: dict[str, int]
    scored_frames: int = 0
    rms_pos_m: float | None = None
    max_pos_m: float | None = None
    mean_tracking_cost: float | None = None
    mode_fraction: dict[str, float] = {}
    fallbacks: int = 0
    failsafe: str = ""
    setpoints: SetpointTiming | None = None
    figures: list[str] = []
    notes: list[str] = []


def _stats(x: np.ndarray) -> tuple[float, float, float]:
    return (float(x.min()), float(x.mean()), float(x.max())) if len(x) else (0.0, 0.0, 0.0)


def setpoint_timing(setpoints: list[tuple[int, AttitudeSetpoint]], status: list[VehicleStatus]) -> SetpointTiming:
    arrive = np.array([t for t, _ in setpoints], dtype=float)
    stamp = np.array([m.stamp_ns for _, m in setpoints], dtype=float)
    apply = np.array([m.apply_at_ns for _, m in setpoints], dtype=float)
    return SetpointTiming(count=len(setpoints), lead_ms=_stats((apply - stamp) / 1e6),
                          latency_ms=_stats((arrive - stamp) / 1e6), interval_ms=_stats(np.diff(arrive) / 1e6),
                          late_at_recorder=int(np.sum(arrive > apply)),
                          late_at_bridge=status[-1].late_setpoints if status else 0)


class RecordedFlight:
    """The topics of one vehicle of a recording, fed to a FlightRecorder."""

    def __init__(self, path: str | Path, vehicle: str = "") -> None:
        from services.experiment.recorder import FlightRecorder

        self.info: RecordingInfo = recording_info(path)
        self.vehicle = vehicle or self.info.metadata.get("stack", {}).get("vehicle", "v1")
        self.recorder = FlightRecorder()
        handlers: dict[str, list] = {}
        self.recorder.attach(lambda what, cb: handlers.setdefault(topic_for(what).suffix, []).append(cb))
        self.setpoints: list[tuple[int, AttitudeSetpoint]] = []
        prefix = f"cf/{self.vehicle}/"
        for r in read_recording(path, [prefix + "**"]):
            suffix = r.topic[len(prefix):]
            for cb in handlers.get(suffix, ()):
                cb(r.msg)
            if suffix == "control/setpoint":
                self.setpoints.append((r.log_time_ns, r.msg))
        self._truth_at_frames()

    def _truth_at_frames(self) -> None:
        """A process recording's truth is not stamped at the frame instants: take the
        nearest sample (within half a frame period) for each frame's instant."""
        truth = self.recorder.truth
        stamps = sorted(truth)
        for st in self.recorder.status.values():
            if st.stamp_ns in truth or not stamps:
                continue
            i = bisect.bisect_left(stamps, st.stamp_ns)
            near = min((j for j in (i - 1, i) if 0 <= j < len(stamps)), key=lambda j: abs(stamps[j] - st.stamp_ns))
            if abs(stamps[near] - st.stamp_ns) <= 25_000_000:
                truth[st.stamp_ns] = truth[stamps[near]]

    def mpc_config(self, override: str | None = None) -> Any:
        """The MPC config the flight was flown with (recorded), or the file ``override``."""
        from schemas.stack import load_toml_struct
        from services.mpc.config import MpcConfig

        return load_toml_struct(override, MpcConfig) if override else mpc_config_of(self.info.metadata)


def summarise(flight: RecordedFlight, out_dir: Path | None, mpc_config: str | None = None) -> FlightSummary:
    """The summary; with ``out_dir`` also the figures (flight: Figs. 14-16; setpoint timing)."""
    from services.experiment.metrics import mode_fractions

    info = flight.info
    s = FlightSummary(file=info.path, truncated=info.truncated, duration_s=(info.end_ns - info.start_ns) / 1e9,
                      messages=info.messages, channels={t: c.count for t, c in info.channels.items()},
                      failsafe=flight.recorder.failsafe())
    if flight.setpoints:
        s.setpoints = setpoint_timing(flight.setpoints, flight.recorder.fcu)
        if out_dir is not None:
            path = out_dir / f"{Path(info.path).stem}-setpoints.png"
            s.figures.append(str(plot_setpoint_timing(flight.setpoints, path)))
    cfg = flight.mpc_config(mpc_config)
    if cfg is None:
        s.notes.append("no MPC config recorded (give --mpc-config): no reference, no flight figure")
        return s
    lg = _scored(flight, cfg, s)
    if lg is None:
        return s
    a = lg.arrays()
    err = np.linalg.norm(a["x_true"][:, :3] - a["x_ref"][:, :3], axis=1)
    s.scored_frames = len(err)
    s.rms_pos_m, s.max_pos_m = float(np.sqrt(np.mean(err ** 2))), float(err.max())
    s.mean_tracking_cost = float(np.mean(a["tracking_cost"]))
    modes = sorted({int(m) for m in a["mode"]})
    s.mode_fraction = {str(k): v for k, v in mode_fractions(a["mode"], modes).items()}
    s.fallbacks = int(sum(f != "" for f in a["fallback"]))
    if out_dir is not None:
        from services.experiment.report import plot_flight

        path = out_dir / f"{Path(info.path).stem}-flight.png"
        plot_flight(a, f"{Path(info.path).name}: reference, mode and tracking cost", path)
        s.figures.insert(0, str(path))
    return s


def _scored(flight: RecordedFlight, cfg: Any, s: FlightSummary) -> Any:
    from services.mpc.reference import load_trajectory

    rec = flight.recorder
    if not rec.reference_frames:
        s.notes.append("the MPC never flew the reference (no `start`): no flight figure")
        return None
    try:
        return rec.scored(rec.reference_frames, load_trajectory(cfg.trajectory),
                          np.r_[cfg.cost.q_pos, cfg.cost.q_vel])
    except (RuntimeError, ValueError) as e:
        s.notes.append(f"flight figure: {e}")
        return None


def plot_setpoint_timing(setpoints: list[tuple[int, AttitudeSetpoint]], path: Path) -> Path:
    """Per setpoint: LET lead (apply_at - stamp), latency (arrival - stamp) and the
    interval between arrivals, against the time of flight."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = setpoints[0][0]
    t = np.array([(a - t0) / 1e9 for a, _ in setpoints])
    stamp = np.array([m.stamp_ns for _, m in setpoints], dtype=float)
    lead = (np.array([m.apply_at_ns for _, m in setpoints]) - stamp) / 1e6
    lat = (np.array([a for a, _ in setpoints]) - stamp) / 1e6
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axes[0].step(t, lead, where="post", label="apply_at - stamp (LET delay)")
    axes[0].plot(t, lat, ".", ms=3, label="arrival - stamp (latency)")
    axes[0].set_ylabel("[ms]")
    axes[0].legend(fontsize=8)
    axes[1].plot(t[1:], np.diff([a for a, _ in setpoints]) / 1e6, ".", ms=3)
    axes[1].set_ylabel("interval [ms]")
    axes[1].set_xlabel("time since the first setpoint [s]")
    fig.suptitle("setpoint timing")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
