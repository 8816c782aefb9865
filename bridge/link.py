"""The MAVLink link (adapter): a pymavlink connection from a URL, MAVLink 2, our HEARTBEAT
at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER), autopilot discovery, optional signing, and a
receive loop on its own thread that hands ``(message, arrival_ns)`` to a non-blocking
callback. Unknown and malformed messages are counted, never fatal.

URLs: ``udpin:HOST:PORT`` (listen; PX4 SITL sends its offboard link to 14540),
``udpout:HOST:PORT``, ``tcp:HOST:PORT`` (ArduPilot SITL serves 5760), ``tcpin:HOST:PORT``,
or a serial device ``/dev/ttyACM0:921600`` (``DEVICE:BAUD``; default baud 57600).
"""
from __future__ import annotations

import hashlib
import logging
import os
import re
import threading
import time
from typing import Any, Callable

os.environ.setdefault("MAVLINK20", "1")  # pymavlink speaks MAVLink 2 from the first byte
from pymavlink import mavutil  # noqa: E402

from bridge.config import LinkConfig  # noqa: E402
from bridge.telemetry import personality_of  # noqa: E402
from services.runtime.clock import Clock, WallClock  # noqa: E402
from services.runtime.ratelog import RateLimitedLog  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink
log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 1.0)

NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "udpbcast:")
RECV_TIMEOUT_S = 0.02


class LinkError(RuntimeError):
    """A connection that cannot be opened (bad URL, device, or key file)."""


def parse_url(url: str) -> tuple[str, int | None]:
    """(pymavlink device string, baud or None). Serial ``DEVICE:BAUD`` is split."""
    if url.startswith(NETWORK_PREFIXES):
        return url, None
    m = re.fullmatch(r"(.+?)(?:[:,](\d+))?", url)
    if not m or not m.group(1):
        raise LinkError(f"cannot parse MAVLink URL {url!r}")
    return m.group(1), int(m.group(2)) if m.group(2) else 57600


def load_signing_key(path: str) -> bytes:
    """32-byte key from a file of 64 hex chars; any other text -> SHA-256 of it."""
    try:
        text = open(path, encoding="utf-8").read().strip()
    except OSError as e:
        raise LinkError(f"signing key file {path!r}: {e}") from None
    if not text:
        raise LinkError(f"signing key file {path!r} is empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


class Autopilot:
    """The discovered autopilot: ids from its HEARTBEAT, personality from its type."""

    def __init__(self, system_id: int, component_id: int, personality: str, mav_type: int) -> None:
        self.system_id, self.component_id = system_id, component_id
        self.personality, self.mav_type = personality, mav_type


class MavLink:
    """``start()`` opens and runs the receive thread; ``send(msg)`` is thread-safe."""

    def __init__(self, cfg: LinkConfig, on_message: Callable[[Any, int], None],
                 clock: Clock | None = None) -> None:
        self.cfg = cfg
        self.on_message = on_message
        self.clock = clock or WallClock()
        self.autopilot: Autopilot | None = None
        self.discovered = threading.Event()
        self.received = self.bad_data = self.unknown = self.errors = self.sent = 0
        self._tx = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_hb_ns = 0
        device, baud = parse_url(cfg.url)
        key = load_signing_key(cfg.signing_key_file) if cfg.signing_key_file else None
        try:
            kw = {"baud": baud} if baud else {}
            self.conn = mavutil.mavlink_connection(device, source_system=cfg.system_id,
                                                   source_component=cfg.component_id,
                                                   dialect="ardupilotmega", autoreconnect=True, **kw)
        except Exception as e:
            raise LinkError(f"cannot open MAVLink {cfg.url!r}: {e}") from None
        self.conn.mav.robust_parsing = True
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=cfg.signing_link_id,
                                    initial_timestamp=None)
        self.mav = self.conn.mav

    # -- sending --------------------------------------------------------------------------
    def send(self, msg) -> bool:
        """Pack and write one message (any thread); False if the write failed (counted)."""
        with self._tx:
            try:
                self.conn.mav.send(msg)
            except Exception as e:  # a closed socket, a full serial buffer
                self.errors += 1
                _rlog.warning("send", "MAVLink send failed: %r", e)
                return False
        self.sent += 1
        return True

    def send_heartbeat(self) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                    mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                    mavlink.MAV_STATE_ACTIVE, 3))

    @property
    def signing_rejects(self) -> int:
        s = self.conn.mav.signing
        return int(s.reject_count + s.badsig_count)

    # -- receiving ------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="mavlink-rx", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            now = self.clock.now_ns()
            if now >= self._next_hb_ns:
                self._next_hb_ns = now + int(self.cfg.heartbeat_period_s * 1e9)
                self.send_heartbeat()
            try:
                m = self.conn.recv_match(blocking=True, timeout=RECV_TIMEOUT_S)
            except Exception as e:  # pymavlink raises on some malformed input or a dead socket
                self.errors += 1
                _rlog.warning("recv", "MAVLink receive error: %r", e)
                time.sleep(0.01)
                continue
            if m is not None:
                self._handle(m, self.clock.now_ns())

    def _handle(self, m, arrival_ns: int) -> None:
        kind = m.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
            return
        if kind.startswith("UNKNOWN_"):
            self.unknown += 1
            return
        self.received += 1
        if kind == "HEARTBEAT":
            self._discover(m)
        elif kind == "TIMESYNC" and m.tc1 == 0:  # the autopilot's request: answer at once
            self.send(mavlink.MAVLink_timesync_message(self.clock.now_ns(), m.ts1))
            return
        try:
            self.on_message(m, arrival_ns)
        except Exception as e:
            self.errors += 1
            _rlog.error("cb", "MAVLink message handler failed: %r", e)

    def _discover(self, m) -> None:
        if self.autopilot is not None or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        self.autopilot = Autopilot(m.get_srcSystem(), m.get_srcComponent(), personality_of(m.autopilot),
                                   int(m.type))
        self.conn.target_system, self.conn.target_component = self.autopilot.system_id, self.autopilot.component_id
        log.info("autopilot found: %s (system %d component %d, MAV_TYPE %d)", self.autopilot.personality,
                 self.autopilot.system_id, self.autopilot.component_id, m.type)
        self.discovered.set()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            self.conn.close()
        except Exception:
            pass
