"""`contractflight mocap`: one rigid body of a motion-capture system (libmotioncapture through
the `motioncapture` package) as the stack's position source on vo/estimate (source "mocap").

A reader thread connects (motioncapture.connect(system, {"hostname": ..., **options}); retried
every 2 s while it fails), waits for each frame and pushes (position, receive instant) of the
configured rigid body to the worker, where MocapEstimator (core.py) makes the estimate.
Health flags: ``disconnected`` (no connection), ``body_missing`` (frames without the body).
"""
from __future__ import annotations

import threading
from typing import Any

from schemas.messages import VoEstimate
from services.mocap.config import MocapConfig
from services.mocap.core import MocapEstimator
from services.runtime.node import Node, run_node

RETRY_S = 2.0


class MocapNode(Node):
    service = "mocap"
    config_type = MocapConfig

    def setup(self) -> None:
        self.core = MocapEstimator(self.config)
        self.pub = self.publisher(VoEstimate)
        self.frames = self.stats.counter("frames", "in")
        self.push = self.input_queue(self.on_pose, maxlen=8)
        self.health.flag("disconnected")
        self._reader = threading.Thread(target=self._read_loop, name="mocap-reader", daemon=True)
        self._reader.start()

    def _connect(self) -> Any:
        import motioncapture  # the field library; imported here so that `--help` needs no binding

        c = self.config
        return motioncapture.connect(c.system, {"hostname": c.hostname, **c.options})

    def _read_loop(self) -> None:
        mc = None
        while not self.stop_event.is_set():
            if mc is None:
                try:
                    mc = self._connect()
                    self.health.flag("disconnected", False)
                except Exception as e:  # noqa: BLE001 - the library raises plain RuntimeErrors
                    self.ratelog.warning("connect", "mocap %s at %s: %s (retrying)", self.config.system,
                                         self.config.hostname, e)
                    self.stop_event.wait(RETRY_S)
                    continue
            mc.waitForNextFrame()
            t_ns = self.clock.now_ns()
            self.frames.count += 1
            body = mc.rigidBodies.get(self.config.rigid_body)
            self.health.flag("body_missing", body is None)
            if body is not None:
                self.push((tuple(body.position), t_ns))

    def on_pose(self, item: tuple[tuple[float, float, float], int]) -> None:
        est = self.core.update(*item)
        if est is not None:
            self.pub.put(est)


def main(argv: list[str]) -> int:
    return run_node(MocapNode, argv, prog="contractflight mocap")
