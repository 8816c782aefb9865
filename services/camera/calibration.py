"""Camera calibration files and chessboard calibration (OpenCV pinhole + plumb_bob).

File formats: TOML (``[camera]`` with width, height, k = [9 floats], d = [...], optional
q_body_cam / t_body_cam_m) written by ``save_calibration``, or an OpenCV calibration YAML
(``image_width``, ``image_height``, ``camera_matrix``, ``distortion_coefficients``, as
written by OpenCV's calibration sample / ROS camera_calibration), read by
``load_calibration``. Both give a CameraInfo (``rectified=False``: raw intrinsics).
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import cv2
import msgspec
import numpy as np
import tomli_w

from schemas.codec import DecodeError, codec_for
from schemas.messages import CameraInfo


class CalibrationError(ValueError):
    """A calibration file or image set that cannot be used (names the file / field)."""


def _from_yaml(path: Path) -> CameraInfo:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise CalibrationError(f"{path}: cannot be read as OpenCV YAML")
    try:
        K = fs.getNode("camera_matrix").mat()
        D = fs.getNode("distortion_coefficients").mat()
        w, h = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
    finally:
        fs.release()
    if K is None or K.shape != (3, 3) or w <= 0 or h <= 0:
        raise CalibrationError(f"{path}: needs camera_matrix (3x3), image_width, image_height")
    d = [] if D is None else [float(v) for v in D.ravel()]
    return CameraInfo(width=w, height=h, k=_k_tuple(K), d=d,
                      distortion_model="plumb_bob" if d else "none")


def load_calibration(path: str | Path) -> CameraInfo:
    """CameraInfo from a TOML or OpenCV YAML calibration file."""
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such calibration file")
    if path.suffix.lower() in (".yaml", ".yml", ".xml"):
        return _from_yaml(path)
    try:
        cam = tomllib.loads(path.read_text())["camera"]
        cam = {k: tuple(v) if k in ("k", "q_body_cam", "t_body_cam_m") else v for k, v in cam.items()}
        codec = codec_for(CameraInfo)  # CameraInfo is array_like: validate by a round trip
        return codec.decode(codec.encode(CameraInfo(**cam)))
    except (tomllib.TOMLDecodeError, KeyError, TypeError, DecodeError) as e:
        raise CalibrationError(f"{path}: not a calibration TOML ([camera] width/height/k/d): {e}") from None


def save_calibration(info: CameraInfo, path: str | Path, rms_px: float | None = None) -> None:
    """Write the ``[camera]`` TOML that load_calibration reads."""
    camera = {k: list(v) if isinstance(v, tuple) else v for k, v in msgspec.structs.asdict(info).items()
              if k not in ("seq", "stamp_ns")}
    data: dict = {"camera": camera}
    if rms_px is not None:
        data["calibration"] = {"rms_reprojection_px": float(rms_px)}
    Path(path).write_text(tomli_w.dumps(data))


def _k_tuple(K: np.ndarray) -> tuple[float, float, float, float, float, float, float, float, float]:
    """CameraInfo.k: a 3x3 camera matrix row-major."""
    a, b, c, d, e, f, g, h, i = (float(v) for v in np.asarray(K).ravel())
    return (a, b, c, d, e, f, g, h, i)


def calibrate_chessboard(images: list[np.ndarray], inner_corners: tuple[int, int],
                         square_m: float) -> tuple[CameraInfo, float, int]:
    """(CameraInfo, rms reprojection error [px], images used) from chessboard views.

    inner_corners: (columns, rows) of inner corners. Images may be gray or BGR.
    """
    cols, rows = inner_corners
    board = np.zeros((cols * rows, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    obj: list[np.ndarray] = []
    img_pts: list[np.ndarray] = []
    size: tuple[int, int] | None = None
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    for image in images:
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        size = (int(gray.shape[1]), int(gray.shape[0]))
        found, corners = cv2.findChessboardCorners(gray, (cols, rows))
        if not found:
            continue
        corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)
        obj.append(board)
        img_pts.append(corners)
    if len(obj) < 3:
        raise CalibrationError(f"chessboard {cols}x{rows} found in {len(obj)} of {len(images)} images; need >= 3")
    assert size is not None  # >= 3 images were read
    rms, K, D, _, _ = cv2.calibrateCamera(obj, img_pts, size, None, None)
    info = CameraInfo(width=size[0], height=size[1], k=_k_tuple(K),
                      d=[float(v) for v in D.ravel()], distortion_model="plumb_bob")
    return info, float(rms), len(obj)
