"""Camera ingest on real OpenCV: a video file written with cv2.VideoWriter, chessboard
calibration on rendered chessboards, undistortion and downsizing."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from schemas.image import frame_to_image
from schemas.messages import CameraFrame, CameraInfo
from services.camera.calibration import CalibrationError, calibrate_chessboard, load_calibration, save_calibration
from services.camera.ingest import FrameIngest, exposure_stamp_ns
from services.camera.video_source import VideoSource

K_TRUE = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
D_TRUE = np.array([-0.25, 0.08, 0.0, 0.0, 0.0])


def _board_image(cols: int = 9, rows: int = 6, cell: int = 40) -> np.ndarray:
    img = np.full(((rows + 3) * cell, (cols + 3) * cell), 255, np.uint8)
    for r in range(rows + 1):
        for c in range(cols + 1):
            if (r + c) % 2 == 0:
                img[(r + 1) * cell:(r + 2) * cell, (c + 1) * cell:(c + 2) * cell] = 0
    return img


def _view(board: np.ndarray, rvec, tvec, distort: bool, cell_m: float = 0.025, cell: int = 40) -> np.ndarray:
    """Image of the board plane (z = 0, board pixel -> metres) seen by K_TRUE (+ D_TRUE)."""
    h, w = 480, 640
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    S = np.array([[cell_m / cell, 0, 0], [0, cell_m / cell, 0], [0, 0, 1.0]])
    H = K_TRUE @ np.column_stack((R[:, 0], R[:, 1], np.asarray(tvec, float))) @ S
    if not distort:
        return cv2.warpPerspective(board, H, (w, h), borderValue=128)
    # distorted pixel -> undistorted normalised -> board pixel
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    pts = cv2.undistortPoints(np.stack((u.ravel(), v.ravel()), 1).reshape(-1, 1, 2), K_TRUE, D_TRUE, P=K_TRUE)
    src = cv2.perspectiveTransform(pts, np.linalg.inv(H)).reshape(h, w, 2)
    return cv2.remap(board, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderValue=128)


POSES = [([0.1, -0.2, 0.0], [-0.12, -0.08, 0.5]), ([-0.3, 0.1, 0.1], [-0.1, -0.06, 0.45]),
         ([0.2, 0.3, -0.1], [-0.14, -0.1, 0.55]), ([0.0, 0.0, 0.3], [-0.1, -0.09, 0.5]),
         ([-0.2, -0.3, 0.0], [-0.12, -0.05, 0.48]), ([0.35, 0.0, 0.2], [-0.08, -0.1, 0.52])]


@pytest.fixture(scope="module")
def distorted_views() -> list[np.ndarray]:
    board = _board_image()
    return [_view(board, r, t, distort=True) for r, t in POSES]


def test_chessboard_calibration_recovers_intrinsics_and_distortion(distorted_views, tmp_path):
    info, rms, used = calibrate_chessboard(distorted_views, (9, 6), 0.025)
    assert used == len(POSES) and rms < 0.5
    K = np.asarray(info.k).reshape(3, 3)
    assert np.allclose(K[[0, 1], [0, 1]], 500.0, rtol=0.02)
    assert np.allclose(K[:2, 2], [320.0, 240.0], atol=5.0)
    assert info.d[0] == pytest.approx(-0.25, abs=0.05)
    path = tmp_path / "cam.toml"
    save_calibration(info, path, rms)
    assert load_calibration(path).k == info.k


def test_undistortion_straightens_the_board(distorted_views):
    info = CameraInfo(width=640, height=480, k=tuple(K_TRUE.ravel()), d=list(D_TRUE))
    ingest = FrameIngest(info)

    def straightness(img):  # rms distance of corner rows from their fitted lines [px]
        found, c = cv2.findChessboardCorners(img, (9, 6))
        assert found
        c = c.reshape(6, 9, 2)
        res = [np.polyfit(row[:, 0], row[:, 1], 1, full=True)[1] for row in c]
        return float(np.sqrt(np.mean(np.concatenate(res)) / 9))

    raw = _view(_board_image(), [0.0, 0.0, 0.0], [-0.15, -0.1125, 0.32], distort=True)
    assert straightness(ingest.rectify(raw)) < 0.3 * straightness(raw)
    assert ingest.info.rectified and ingest.info.d == []


def test_opencv_yaml_calibration_is_read(tmp_path):
    path = tmp_path / "cam.yaml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K_TRUE)
    fs.write("distortion_coefficients", D_TRUE.reshape(1, 5))
    fs.release()
    info = load_calibration(path)
    assert info.k == tuple(K_TRUE.ravel()) and info.d == pytest.approx(list(D_TRUE))
    with pytest.raises(CalibrationError):
        load_calibration(tmp_path / "missing.toml")


def test_video_file_frames_are_ingested_as_downsized_mono8(tmp_path):
    path = str(tmp_path / "clip.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter.fourcc(*"MJPG"), 20.0, (640, 480))
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    for k in range(10):
        frame = np.zeros((480, 640, 3), np.uint8)
        cv2.rectangle(frame, (50 + 20 * k, 100), (150 + 20 * k, 200), (0, 200, 255), -1)
        frame[300:, :] = rng.integers(0, 255, (180, 640, 3), dtype=np.uint8)
        writer.write(frame)
    writer.release()
    source = VideoSource(path)
    info = CameraInfo(width=640, height=480, k=(400.0, 0, 319.5, 0, 400.0, 239.5, 0, 0, 1), rectified=True)
    ingest = FrameIngest(info, width_px=320)
    frames: list[CameraFrame] = []
    while (got := source.read()) is not None:
        image, _ = got
        frames.append(ingest.process(image, exposure_stamp_ns(1_000_000_000 + len(frames) * 50_000_000, 0.01),
                                     len(frames)))
    source.close()
    assert len(frames) == 10
    f = frames[4]
    assert (f.width, f.height, f.encoding, len(f.data)) == (320, 240, "mono8", 320 * 240)
    assert f.stamp_ns == 1_000_000_000 + 4 * 50_000_000 - 10_000_000
    img = frame_to_image(f)
    assert img.shape == (240, 320)
    assert img[75, 65] > 100 and img[20, 300] < 20  # the moving box, the black background
    assert ingest.info.k[0] == pytest.approx(200.0) and ingest.info.k[2] == pytest.approx(159.5)


def test_bad_sources_and_frames_raise_clear_errors(tmp_path):
    with pytest.raises(OSError):
        VideoSource(str(tmp_path / "nope.avi"))
    ingest = FrameIngest(CameraInfo(width=640, height=480, k=tuple(K_TRUE.ravel())))
    with pytest.raises(ValueError):
        ingest.rectify(np.zeros((100, 100), np.uint8))
    with pytest.raises(ValueError):
        ingest.rectify(np.zeros((480, 640), np.float32))


def test_calibration_reports_held_out_rms_coverage_and_writes_the_mounting(distorted_views):
    from services.camera.calibration import DOWNWARD_Q_BODY_CAM, calibrate_with_report

    info, report = calibrate_with_report(distorted_views, (9, 6), 0.025)
    assert report.used == len(POSES) and report.held_out_rms_px < 1.0  # view 4 of 6 was left out of the fit
    assert 0.0 < report.coverage <= 1.0
    assert info.d[4] == 0.0  # k3 fixed by default
    assert report.corner_shift_px < 0.2 * 640
    assert info.q_body_cam == DOWNWARD_Q_BODY_CAM  # the mounting, not identity
    mounted = (1.0, 0.0, 0.0, 0.0)
    assert calibrate_with_report(distorted_views, (9, 6), 0.025, q_body_cam=mounted)[0].q_body_cam == mounted
