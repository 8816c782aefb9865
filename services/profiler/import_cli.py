"""`contractflight profile import`: make a profiling data set from a video file or a
recording, with the truth from an autopilot log or motion capture, the clocks aligned
(services/profiler/import_data.py). Prints the offsets found and their confidence;
refuses an ambiguous offset (give it by hand with --offset / --truth-offset)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from services.camera.calibration import CalibrationError, load_calibration
from services.profiler.clock_align import AlignConfig, AmbiguousOffset
from services.profiler.import_data import ImportConfig, ImportReport, import_truth, import_video
from services.profiler.pose_log import PoseLogError, read_pose_log


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="contractflight profile import", description=__doc__)
    p.add_argument("input", help="a video file (with --camera and --log) or a recording .mcap (with --truth)")
    p.add_argument("--camera", help="calibration TOML/YAML of the video's camera (`contractflight camera calibrate`)")
    p.add_argument("--log", help="autopilot log of the video's flight: ArduPilot .bin, PX4 .ulg or a pose .csv "
                                 "(attitude, range and, without --truth, the truth)")
    p.add_argument("--truth", help="ground truth: a motion-capture pose .csv, a mocap node recording .mcap, "
                                   "or an autopilot log (.bin, .ulg)")
    p.add_argument("--world-frame", default="ned", choices=["ned", "zup_xnorth"], help="axes of a pose .csv")
    p.add_argument("--offset", type=float, help="video offset t_log = t_video + OFFSET [s] (no search)")
    p.add_argument("--truth-offset", type=float, help="truth offset t_truth = t_dataset + OFFSET [s] (no search)")
    p.add_argument("--search", type=float, default=0.0, help="largest |offset| searched [s] (default: any)")
    p.add_argument("--out", required=True, help="data set .mcap to write")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    return p


def _print(report: ImportReport, out: str) -> None:
    for name, off in (("video", report.video_offset), ("truth", report.truth_offset)):
        if off is not None:
            print(f"{name}: {off.describe()}")
    if report.tilt_diff_deg is not None:
        print(f"truth: aligned attitudes differ by {report.tilt_diff_deg:.2f} deg of tilt (median)")
    for note in report.notes:
        print(note)
    print(f"wrote {out}: {report.frames} frames")


def main(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    out = Path(args.out)
    if out.exists() and not args.force:
        print(f"contractflight profile import: {out} exists; not overwritten (give --force)", file=sys.stderr)
        return 2
    if out.exists():
        out.unlink()
    cfg = ImportConfig(align=AlignConfig(search_s=args.search))
    try:
        truth = read_pose_log(args.truth, args.world_frame) if args.truth else None
        if Path(args.input).suffix.lower() == ".mcap":
            if truth is None:
                raise PoseLogError("a recording needs --truth (the video path takes --camera and --log)")
            report = import_truth(args.input, truth, out, args.truth_offset, cfg)
        else:
            if not args.camera or not args.log:
                raise PoseLogError("a video needs --camera (its calibration) and --log (the autopilot log)")
            report = import_video(args.input, load_calibration(args.camera), read_pose_log(args.log, args.world_frame),
                                  out, truth, args.offset, args.truth_offset, cfg)
    except (PoseLogError, AmbiguousOffset, CalibrationError) as e:
        print(f"contractflight profile import: {e}", file=sys.stderr)
        return 2
    _print(report, str(out))
    return 0
