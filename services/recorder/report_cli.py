"""`contractflight report FILE.mcap`: the recorded flight's figures (PNG: reference against
position, mode and tracking cost as the report's Figs. 14-16; setpoint timing) and its
summary, as text or ``--json``.

Exit codes: 0 done; 1 the file holds no flight (nothing to draw); 2 bad arguments or not
a recording.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import msgspec

from services.recorder.flight_report import FlightSummary, RecordedFlight, summarise
from services.recorder.mcap_reader import RecordingError


def _text(s: FlightSummary) -> str:
    lines = [f"{s.file}: {s.duration_s:.1f} s, {s.messages} messages on {len(s.channels)} channels"
             + (" (cut short: read to the last whole chunk)" if s.truncated else "")]
    if s.scored_frames and s.rms_pos_m is not None and s.max_pos_m is not None:
        lines.append(f"reference: {s.scored_frames} frames, position error rms {s.rms_pos_m * 100:.1f} cm, "
                     f"max {s.max_pos_m * 100:.1f} cm, mean tracking cost {s.mean_tracking_cost:.4f}")
        lines.append("modes: " + ", ".join(f"{k}: {v:.0%}" for k, v in s.mode_fraction.items())
                     + f"; fallbacks {s.fallbacks}" + (f"; failsafe {s.failsafe}" if s.failsafe else ""))
    if s.setpoints:
        p = s.setpoints
        lines.append(f"setpoints: {p.count}, lead {p.lead_ms[1]:.1f} ms, latency {p.latency_ms[1]:.1f} ms "
                     f"(max {p.latency_ms[2]:.1f}), interval {p.interval_ms[1]:.1f} ms, "
                     f"late at the bridge {p.late_at_bridge}")
    lines += [f"wrote {f}" for f in s.figures] + [f"note: {n}" for n in s.notes]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight report", description=__doc__.splitlines()[0],
                                epilog="exit codes: 0 done, 1 no flight in the file, 2 bad arguments or file")
    p.add_argument("file", help="the recording (.mcap)")
    p.add_argument("--out", metavar="DIR", help="directory of the figures (default: beside the file)")
    p.add_argument("--no-figures", action="store_true", help="the summary only")
    p.add_argument("--vehicle", default="", help="vehicle of the recording to report (default: the recorder's)")
    p.add_argument("--mpc-config", metavar="FILE", help="MPC config for the reference and cost "
                                                        "(default: the one recorded with the flight)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = p.parse_args(argv)
    if not Path(args.file).is_file():
        print(f"contractflight report: {args.file}: no such file", file=sys.stderr)
        return 2
    try:
        flight = RecordedFlight(args.file, args.vehicle)
    except RecordingError as e:
        print(f"contractflight report: {e}", file=sys.stderr)
        return 2
    out = None if args.no_figures else Path(args.out) if args.out else Path(args.file).parent
    summary = summarise(flight, out, args.mpc_config)
    print(msgspec.json.encode(summary).decode() if args.json else _text(summary))
    return 0 if summary.setpoints or summary.scored_frames else 1
