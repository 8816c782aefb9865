"""Camera ingest core: raw image -> stamped, rectified, optionally downsized mono8
CameraFrame (+ the CameraInfo that describes it). Undistortion uses maps precomputed
once (cv2.initUndistortRectifyMap, new camera matrix with alpha = 0: no black border),
so a frame costs one cv2.remap (and one cv2.resize when downsizing)."""
from __future__ import annotations

import msgspec
import numpy as np

from schemas.image import image_to_frame
from schemas.messages import CameraFrame, CameraInfo


class IngestConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """source: OpenCV VideoCapture source: a device index ("0"), a file path, or a
    GStreamer / RTSP URL; "sim" subscribes the sim camera topic instead.
    calibration: calibration file (TOML/YAML; "" = the sim's CameraInfo / no undistortion).
    latency_s: arrival minus mid-exposure when the backend gives no timestamp [s].
    use_device_timestamp: trust CAP_PROP_POS_MSEC as a device timestamp (live devices).
    width_px: output width [px] (0 = keep); height follows the aspect ratio.
    max_rate_hz: frames faster than this are dropped and counted (0 = no limit).
    camera_id: CameraFrame.camera_id. q_body_cam: mounting (camera optical -> body FRD).
    """

    source: str = "sim"
    calibration: str = ""
    latency_s: float = 0.0
    use_device_timestamp: bool = False
    width_px: int = 0
    max_rate_hz: float = 0.0
    camera_id: str = "down"
    q_body_cam: tuple[float, float, float, float] = (0.7071067811865476, 0.0, 0.0, 0.7071067811865476)


def exposure_stamp_ns(arrival_ns: int, latency_s: float, device_stamp_ns: int | None = None) -> int:
    """Mid-exposure time: the device timestamp when given, else arrival - latency [ns]."""
    if device_stamp_ns is not None:
        return int(device_stamp_ns)
    return int(arrival_ns - round(latency_s * 1e9))


class FrameIngest:
    """``process(image, stamp_ns, seq) -> CameraFrame``; ``info`` describes the output."""

    def __init__(self, raw: CameraInfo, width_px: int = 0, camera_id: str = "down") -> None:
        self.raw = raw
        K = np.asarray(raw.k, float).reshape(3, 3)
        D = np.asarray(raw.d, float) if raw.d else np.zeros(0)
        size = (raw.width, raw.height)
        self._maps = None
        if not raw.rectified and D.size and np.any(D != 0):
            import cv2  # OpenCV only where a frame needs it (rectified mono8 sim frames do not)

            K_new, _ = cv2.getOptimalNewCameraMatrix(K, D, size, 0.0, size)
            self._maps = cv2.initUndistortRectifyMap(K, D, None, K_new, size, cv2.CV_16SC2)
            K = K_new
        self._out_size = size
        if width_px and width_px != raw.width:
            s = width_px / raw.width
            self._out_size = (width_px, int(round(raw.height * s)))
            # scale about pixel centres: f' = f s, c' = (c + 0.5) s - 0.5
            K = np.array([[K[0, 0] * s, 0.0, (K[0, 2] + 0.5) * s - 0.5],
                          [0.0, K[1, 1] * s, (K[1, 2] + 0.5) * s - 0.5], [0.0, 0.0, 1.0]])
        self.info = msgspec.structs.replace(
            raw, width=self._out_size[0], height=self._out_size[1], k=tuple(float(v) for v in K.ravel()),
            d=[], distortion_model="none", rectified=True, camera_id=camera_id)
        self.camera_id = camera_id

    def to_mono8(self, image: np.ndarray) -> np.ndarray:
        """Gray uint8 (H, W) from gray, BGR, BGRA or 16-bit input."""
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        if image.ndim == 3:
            import cv2

            code = cv2.COLOR_BGRA2GRAY if image.shape[2] == 4 else cv2.COLOR_BGR2GRAY
            image = cv2.cvtColor(image, code)
        if image.dtype != np.uint8:
            raise ValueError(f"unsupported image dtype {image.dtype}")
        return image

    def rectify(self, image: np.ndarray) -> np.ndarray:
        gray = self.to_mono8(image)
        if gray.shape != (self.raw.height, self.raw.width):
            raise ValueError(f"frame is {gray.shape[1]}x{gray.shape[0]}, calibration is "
                             f"{self.raw.width}x{self.raw.height}")
        if self._maps is not None:
            import cv2

            gray = cv2.remap(gray, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        if self._out_size != (self.raw.width, self.raw.height):
            import cv2

            gray = cv2.resize(gray, self._out_size, interpolation=cv2.INTER_AREA)
        return gray

    def process(self, image: np.ndarray, stamp_ns: int, seq: int) -> CameraFrame:
        out = self.rectify(image)
        return image_to_frame(out, seq=seq, stamp_ns=stamp_ns, camera_id=self.camera_id)
