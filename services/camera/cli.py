"""`contractflight camera`: run the camera ingest node, or `contractflight camera
calibrate IMAGES... --board 9x6 --square 0.025 --out cam.toml` to calibrate from
chessboard images."""
from __future__ import annotations

import argparse
import sys

#: acceptance of a calibration: image coverage [0..1], held-out rms [px], corner shift [share of width]
MIN_COVERAGE, MAX_HELD_OUT_RMS_PX, MAX_CORNER_SHIFT = 0.5, 1.0, 0.1


def _problems(report, width_px: int) -> list[str]:
    out = []
    if report.coverage < MIN_COVERAGE:
        out.append(f"the board covered {report.coverage:.0%} of the image grid (< {MIN_COVERAGE:.0%}): "
                   "move it into the corners")
    if not report.held_out_rms_px <= MAX_HELD_OUT_RMS_PX:
        out.append(f"held-out views reproject at {report.held_out_rms_px:.2f} px (> {MAX_HELD_OUT_RMS_PX} px)")
    if report.corner_shift_px > MAX_CORNER_SHIFT * width_px:
        out.append(f"the distortion moves the image corners by {report.corner_shift_px:.0f} px: a degenerate fit")
    return out


def calibrate_main(argv: list[str]) -> int:
    import cv2  # here: the ingest of sim frames runs without OpenCV
    import numpy as np

    from services.camera.calibration import (
        DOWNWARD_Q_BODY_CAM,
        CalibrationError,
        calibrate_with_report,
        save_calibration,
    )

    p = argparse.ArgumentParser(prog="contractflight camera calibrate",
                                description="Pinhole + plumb_bob calibration from chessboard images.")
    p.add_argument("images", nargs="+", help="chessboard image files")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS")
    p.add_argument("--square", type=float, default=0.025, help="square side [m]")
    p.add_argument("--out", default="deploy/camera/calibration.toml", help="calibration TOML to write")
    p.add_argument("--free-k3", action="store_true", help="fit k3 too (wide-angle lenses; default k3 = 0)")
    p.add_argument("--q-body-cam", type=float, nargs=4, default=list(DOWNWARD_Q_BODY_CAM), metavar=("W", "X", "Y", "Z"),
                   help="mounting, camera optical -> body FRD (default: downward, image top forward)")
    p.add_argument("--accept", action="store_true", help="write the file even if the checks fail")
    args = p.parse_args(argv)
    cols, rows = (int(v) for v in args.board.lower().split("x"))
    images = [cv2.imread(path, cv2.IMREAD_GRAYSCALE) for path in args.images]
    missing = [path for path, img in zip(args.images, images, strict=True) if img is None]
    if missing:
        print(f"cannot read: {', '.join(missing)}", file=sys.stderr)
        return 2
    try:
        q = (args.q_body_cam[0], args.q_body_cam[1], args.q_body_cam[2], args.q_body_cam[3])
        info, report = calibrate_with_report([np.asarray(img) for img in images], (cols, rows), args.square,
                                             q_body_cam=q, fix_k3=not args.free_k3)
    except CalibrationError as e:
        print(f"calibration failed: {e}", file=sys.stderr)
        return 1
    problems = _problems(report, info.width)
    for text in problems:
        print(f"calibration check: {text}", file=sys.stderr)
    if problems and not args.accept:
        print("not written (give --accept to write it anyway)", file=sys.stderr)
        return 1
    save_calibration(info, args.out, report.rms_px)
    print(f"{report.used}/{len(images)} images used, rms {report.rms_px:.3f} px, "
          f"held-out {report.held_out_rms_px:.3f} px, "
          f"coverage {report.coverage:.0%}; k={info.k}; d={info.d}; wrote {args.out}")
    return 0


def main(argv: list[str]) -> int:
    if argv and argv[0] == "calibrate":
        return calibrate_main(argv[1:])
    from services.camera.node import main as node_main

    return node_main(argv)
