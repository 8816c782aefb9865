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


#: camera optical -> body FRD of a downward camera, image top = body forward (90 deg about z)
DOWNWARD_Q_BODY_CAM = (0.7071067811865476, 0.0, 0.0, 0.7071067811865476)


class CalibrationReport(msgspec.Struct, frozen=True):
    """rms_px: fit rms [px]; held_out_rms_px: rms of the views left out of the fit,
    reprojected with the fitted intrinsics after a pose-only solvePnP (NaN with < 4
    views) [px]; coverage: share of a 4x3 image grid holding a chessboard corner [0..1];
    used: views with the board found; corner_shift_px: how far the distortion moves the
    image corners (a degenerate fit moves them by hundreds of px) [px]."""

    rms_px: float
    held_out_rms_px: float
    coverage: float
    used: int
    corner_shift_px: float


def _coverage(img_pts: list[np.ndarray], size: tuple[int, int], nx: int = 4, ny: int = 3) -> float:
    pts = np.concatenate([p.reshape(-1, 2) for p in img_pts])
    ix = np.clip((pts[:, 0] * nx / size[0]).astype(int), 0, nx - 1)
    iy = np.clip((pts[:, 1] * ny / size[1]).astype(int), 0, ny - 1)
    return len(set(zip(ix.tolist(), iy.tolist(), strict=True))) / (nx * ny)


def _corner_shift_px(K: np.ndarray, D: np.ndarray, size: tuple[int, int]) -> float:
    """Largest move of the four image corners by undistortion [px]."""
    w, h = size
    corners = np.array([[[0, 0]], [[w - 1, 0]], [[0, h - 1]], [[w - 1, h - 1]]], np.float64)
    und = cv2.undistortPoints(corners, K, D, P=K)
    return float(np.max(np.linalg.norm(und - corners, axis=2)))


def _held_out_rms(obj, img_pts, K, D) -> float:
    """rms [px] of views reprojected after a pose-only fit with the given intrinsics."""
    sq, n = 0.0, 0
    for o, p in zip(obj, img_pts, strict=True):
        ok, rvec, tvec = cv2.solvePnP(o, p, K, D, flags=cv2.SOLVEPNP_IPPE)  # planar board
        if not ok:
            return float("inf")
        proj, _ = cv2.projectPoints(o, rvec, tvec, K, D)
        sq += float(np.sum((proj.reshape(-1, 2) - np.asarray(p).reshape(-1, 2)) ** 2))
        n += len(o)
    return float(np.sqrt(sq / max(n, 1)))


def calibrate_chessboard(images: list[np.ndarray], inner_corners: tuple[int, int], square_m: float,
                         q_body_cam: tuple[float, float, float, float] = DOWNWARD_Q_BODY_CAM,
                         fix_k3: bool = True, held_out_every: int = 4) -> tuple[CameraInfo, float, int]:
    """(CameraInfo, rms reprojection error [px], images used) from chessboard views.

    inner_corners: (columns, rows) of inner corners. Images may be gray or BGR.
    q_body_cam: the mounting written into the CameraInfo (camera optical -> body FRD).
    fix_k3: keep k3 = 0 (the default for normal lenses: a free k3 fits noise at the image
    corners). held_out_every: every n-th view is left out of the fit and reprojected
    (calibrate_with_report gives the figures).
    """
    info, report = calibrate_with_report(images, inner_corners, square_m, q_body_cam, fix_k3, held_out_every)
    return info, report.rms_px, report.used


def calibrate_with_report(images: list[np.ndarray], inner_corners: tuple[int, int], square_m: float,
                          q_body_cam: tuple[float, float, float, float] = DOWNWARD_Q_BODY_CAM,
                          fix_k3: bool = True, held_out_every: int = 4) -> tuple[CameraInfo, CalibrationReport]:
    """calibrate_chessboard with its CalibrationReport (held-out rms, coverage, corner shift)."""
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
    held = [i for i in range(len(obj)) if held_out_every and len(obj) >= 4 and i % held_out_every == held_out_every - 1]
    fit = [i for i in range(len(obj)) if i not in held]
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, D, _, _ = cv2.calibrateCamera([obj[i] for i in fit], [img_pts[i] for i in fit], size, None, None,
                                          flags=flags)
    held_rms = _held_out_rms([obj[i] for i in held], [img_pts[i] for i in held], K, D) if held else float("nan")
    report = CalibrationReport(rms_px=float(rms), held_out_rms_px=held_rms, coverage=_coverage(img_pts, size),
                               used=len(obj), corner_shift_px=_corner_shift_px(K, D, size))
    info = CameraInfo(width=size[0], height=size[1], k=_k_tuple(K), d=[float(v) for v in D.ravel()],
                      distortion_model="plumb_bob", q_body_cam=q_body_cam)
    return info, report
