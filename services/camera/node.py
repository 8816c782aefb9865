"""Camera ingest node: OpenCV VideoCapture (reader thread, newest frame wins) or the sim
camera topic -> stamped rectified mono8 CameraFrame + CameraInfo (re-sent every second
for nodes that join later).

Every source frame is counted in Health on the pseudo-topic ``source:<source>`` (in):
``count`` frames read, ``drops`` frames not published: overwritten before the worker took
them, above max_rate_hz, late (stamp not after the last published one), before any
CameraInfo, or rejected by the ingest core. A video file is played at its own frame rate
(CAP_PROP_FPS), as a camera would deliver it, not at decode speed."""
from __future__ import annotations

import threading
import time

import msgspec

from schemas.image import frame_to_image
from schemas.messages import CameraFrame, CameraInfo
from services.camera.ingest import FrameIngest, IngestConfig, exposure_stamp_ns
from services.runtime.node import Node, run_node


class CameraNode(Node):
    """Camera ingest (OpenCV device/file/URL or the sim camera)."""

    service = "camera"
    config_type = IngestConfig

    def setup(self) -> None:
        c = self.config
        self.frame_pub = self.publisher("camera/frame")
        self.info_pub = self.publisher("camera/info")
        self.ingest: FrameIngest | None = None
        self.seq = 0
        self.frames = self.stats.counter(f"source:{c.source}", "in")
        self._last_stamp: int | None = None
        if c.calibration:  # intrinsics from the file, the mounting from this node's config
            from services.camera.calibration import load_calibration  # OpenCV: only with a file

            self._start_ingest(msgspec.structs.replace(load_calibration(c.calibration), q_body_cam=c.q_body_cam))
        self.every(1.0, lambda now: self.ingest and self.info_pub.put(self.ingest.info))
        if c.source == "sim":
            self.subscribe("sim/camera_info", self.on_sim_info, latest=True)
            self.subscribe("sim/camera", self.on_sim_frame, latest=True)
            return
        from services.camera.video_source import VideoSource  # OpenCV: not for sim frames

        self.source = VideoSource(c.source, c.use_device_timestamp)
        self._slot: tuple | None = None
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read_loop, name="camera-reader", daemon=True)
        self._reader.start()
        self.every(0.002, self.poll)

    def _start_ingest(self, info: CameraInfo) -> None:
        self.ingest = FrameIngest(info, self.config.width_px, self.config.camera_id)
        self.info_pub.put(self.ingest.info)

    def _read_loop(self) -> None:
        from services.camera.video_source import next_file_frame_s

        period_s = self.source.file_period_s
        next_t = time.monotonic()
        while not self.stop_event.is_set():
            got = self.source.read()
            if got is None:
                self.ratelog.warning("eof", "source %s gave no frame", self.config.source)
                self.stop_event.wait(0.05)
                continue
            if period_s:  # a file: deliver at its frame rate
                next_t = next_file_frame_s(next_t, time.monotonic(), period_s)
                self.stop_event.wait(max(0.0, next_t - time.monotonic()))
            with self._lock:
                self.frames.count += 1
                self.frames.drops += self._slot is not None
                self._slot = (got[0], got[1], self.clock.now_ns())

    def poll(self, now_ns: int) -> None:
        with self._lock:
            slot, self._slot = self._slot, None
        if slot is None:
            return
        image, device_ns, arrival_ns = slot
        if self.ingest is None:
            h, w = image.shape[:2]
            k = (float(w), 0, (w - 1) / 2, 0, float(w), (h - 1) / 2, 0, 0, 1)  # pinhole, f = width
            self._start_ingest(CameraInfo(width=w, height=h, k=k, q_body_cam=self.config.q_body_cam, rectified=True))
        self._publish(image, exposure_stamp_ns(arrival_ns, self.config.latency_s, device_ns))

    def on_sim_info(self, info: CameraInfo) -> None:
        if self.ingest is None:
            self._start_ingest(info)

    def on_sim_frame(self, frame: CameraFrame) -> None:
        self.frames.count += 1
        if self.ingest is None:
            self.frames.drops += 1
            self.ratelog.warning("noinfo", "sim frame dropped: no sim/camera_info yet")
            return
        try:
            image = frame_to_image(frame)
        except ValueError as e:
            self.frames.drops += 1
            self.health.error(f"sim frame {frame.seq}: {e}")
            return
        self._publish(image, frame.stamp_ns)

    def _publish(self, image, stamp_ns: int) -> None:
        c = self.config
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            self.frames.drops += 1
            self.ratelog.warning("late", "late frame dropped: stamp %d <= last %d", stamp_ns, self._last_stamp)
            return
        if c.max_rate_hz > 0 and self._last_stamp is not None and stamp_ns - self._last_stamp < 1e9 / c.max_rate_hz:
            self.frames.drops += 1
            return
        assert self.ingest is not None  # callers drop frames until there is a CameraInfo
        try:
            msg = self.ingest.process(image, stamp_ns, self.seq)
        except ValueError as e:
            self.frames.drops += 1
            self.health.error(str(e))
            return
        self._last_stamp = stamp_ns
        self.seq += 1
        self.frame_pub.put(msg)

    def teardown(self) -> None:
        if self.config.source != "sim":
            self.source.close()


def main(argv: list[str]) -> int:
    return run_node(CameraNode, argv)
