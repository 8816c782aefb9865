"""`contractflight camera`: run the camera ingest node, or `contractflight camera
calibrate IMAGES... --board 9x6 --square 0.025 --out cam.toml` to calibrate from
chessboard images."""
from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np

from services.camera.calibration import CalibrationError, calibrate_chessboard, save_calibration


def calibrate_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight camera calibrate",
                                description="Pinhole + plumb_bob calibration from chessboard images.")
    p.add_argument("images", nargs="+", help="chessboard image files")
    p.add_argument("--board", default="9x6", help="inner corners COLSxROWS")
    p.add_argument("--square", type=float, default=0.025, help="square side [m]")
    p.add_argument("--out", default="deploy/camera/calibration.toml", help="calibration TOML to write")
    args = p.parse_args(argv)
    cols, rows = (int(v) for v in args.board.lower().split("x"))
    images = [cv2.imread(path, cv2.IMREAD_GRAYSCALE) for path in args.images]
    missing = [path for path, img in zip(args.images, images, strict=True) if img is None]
    if missing:
        print(f"cannot read: {', '.join(missing)}", file=sys.stderr)
        return 2
    try:
        info, rms, used = calibrate_chessboard([np.asarray(img) for img in images], (cols, rows), args.square)
    except CalibrationError as e:
        print(f"calibration failed: {e}", file=sys.stderr)
        return 1
    save_calibration(info, args.out, rms)
    print(f"{used}/{len(images)} images used, rms reprojection {rms:.3f} px; k={info.k}; d={info.d}; wrote {args.out}")
    return 0


def main(argv: list[str]) -> int:
    if argv and argv[0] == "calibrate":
        return calibrate_main(argv[1:])
    from services.camera.node import main as node_main

    return node_main(argv)
