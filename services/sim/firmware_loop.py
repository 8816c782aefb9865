"""A running firmware in the loop: the serve thread (firmware_links.serve) and the firmware
process the sim started (firmware_process), started and stopped in the one safe order.

The order matters on the way down: a lockstep firmware blocks in its physics wait when nobody
answers (ArduPilot's SIM_JSON recv_fdm loops until a state arrives and never looks at its
SIGTERM flag), so the firmware is stopped first, while its frames are still answered, and
only then the serve thread. ``stop`` returns the firmware's exit code.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from services.sim.firmware_links import serve
from services.sim.firmware_process import FirmwareProcess

log = logging.getLogger(__name__)


class FirmwareLoop:
    """``start(process_factory)`` then ``stop()``; ``server`` / ``core`` / ``process`` exposed."""

    def __init__(self, server: Any, core: Any, on_frame: Callable[[], None]) -> None:
        self.server, self.core, self.on_frame = server, core, on_frame
        self.process: FirmwareProcess | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=serve, args=(server, core, self._stop, on_frame),
                                        name="sim-firmware", daemon=True)

    def start(self, process_factory: Callable[[], FirmwareProcess | None]) -> None:
        """Serve first (the port is bound already), then start the firmware (if any)."""
        self._thread.start()
        try:
            self.process = process_factory()
        except BaseException:
            self.stop()
            raise

    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self, join_s: float = 2.0) -> int | None:
        code = self.process.stop() if self.process is not None else None
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(join_s)
        self.server.close()
        log.info("firmware lockstep: %s", self.core.counters())
        return code
