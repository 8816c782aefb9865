"""The MAVLink link (adapter): a pymavlink connection from a URL, MAVLink 2, our HEARTBEAT
(MAV_TYPE_ONBOARD_CONTROLLER), autopilot discovery, optional signing, and the messages the
bridge sends (SET_ATTITUDE_TARGET, COMMAND_LONG, PARAM_REQUEST_READ / PARAM_SET, TIMESYNC),
so no other module builds a raw MAVLink message. Unknown and malformed messages are
counted, never fatal.

URLs: ``udpin:HOST:PORT`` (listen; PX4 SITL sends its offboard link to 14540),
``udpout:HOST:PORT``, ``tcp:HOST:PORT`` (ArduPilot SITL serves 5760), ``tcpin:HOST:PORT``,
a serial device ``/dev/ttyACM0:921600`` (``DEVICE:BAUD``; default baud 57600), or
``inproc:NAME``: the companion end of an in-process pipe (services/runtime/mavlink_pipe.py)
carrying the same MAVLink 2 bytes.

Delivery: ``start(input_queue)`` takes the node's ``input_queue`` factory; every received
message reaches ``on_message(msg, arrival_ns)`` on the node's worker. Sockets and serial
ports have a receive thread that parses and pushes ``(msg, arrival_ns)``; a pipe has no
thread: its bytes are pushed as they come and parsed here on the worker, in order, so a
lockstep run is deterministic.
"""
from __future__ import annotations

import logging
import os
import re
import threading
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # pymavlink speaks MAVLink 2 from the first byte
from pymavlink import mavutil  # noqa: E402

from bridge.commands import Pending  # noqa: E402
from bridge.config import LinkConfig  # noqa: E402
from bridge.param_sync import ParamOut, ParamWrite  # noqa: E402
from bridge.setpoint_map import MavSetpoint  # noqa: E402
from schemas.mavlink_protocol import SigningKeyError, personality_of, signing_key  # noqa: E402
from services.runtime import mavlink_pipe  # noqa: E402
from services.runtime.clock import Clock, WallClock  # noqa: E402
from services.runtime.ratelog import RateLimitedLog  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink
log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 1.0)

NETWORK_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "udpbcast:")
INPROC_PREFIX = "inproc:"
RECV_TIMEOUT_S = 0.02
#: bound of the node's queue of received messages (or pipe chunks) [items]
RX_QUEUE = 1024
#: pymavlink's signing timestamp epoch, 2015-01-01 UTC [s since 1970]
SIGNING_EPOCH_S = 1420070400

#: Node.input_queue: (callback, maxlen, on_drop) -> a thread-safe push
InputQueue = Callable[..., Any]


class LinkError(RuntimeError):
    """A connection that cannot be opened (bad URL, device, or key file)."""


def parse_url(url: str) -> tuple[str, int | None]:
    """(pymavlink device string, baud or None). Serial ``DEVICE:BAUD`` is split."""
    if url.startswith(NETWORK_PREFIXES) or url.startswith(INPROC_PREFIX):
        return url, None
    m = re.fullmatch(r"(.+?)(?:[:,](\d+))?", url)
    if not m or not m.group(1):
        raise LinkError(f"cannot parse MAVLink URL {url!r}")
    return m.group(1), int(m.group(2)) if m.group(2) else 57600


class Autopilot:
    """The discovered autopilot: ids from its HEARTBEAT, personality from its type."""

    def __init__(self, system_id: int, component_id: int, personality: str, mav_type: int) -> None:
        self.system_id, self.component_id = system_id, component_id
        self.personality, self.mav_type = personality, mav_type


class _PipeFile:
    """What pymavlink writes packed messages to, for an ``inproc:`` pipe end."""

    def __init__(self, end: Any) -> None:
        self.end = end

    def write(self, data: bytes) -> None:
        self.end.send(bytes(data))


class MavLink:
    """See the module doc. ``send*`` are thread-safe; they return False (counted) when the
    write fails or no autopilot has been discovered yet."""

    def __init__(self, cfg: LinkConfig, on_message: Callable[[Any, int], None],
                 clock: Clock | None = None, wanted: frozenset[str] | None = None) -> None:
        self.cfg = cfg
        self.on_message = on_message
        self.clock = clock or WallClock()
        self.wanted = wanted
        self.autopilot: Autopilot | None = None
        self.received = self.bad_data = self.unknown = self.errors = self.sent = self.dropped = 0
        self.handler_errors = 0
        self._tx = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_hb_ns = self._next_timesync_ns = 0
        self._t0_ns = self.clock.now_ns()
        try:
            key = signing_key(path=cfg.signing_key_file) if cfg.signing_key_file else None
        except SigningKeyError as e:
            raise LinkError(str(e)) from None
        self.conn: Any = None
        self._pipe: Any = None
        if cfg.url.startswith(INPROC_PREFIX):
            self._pipe = _open_pipe(cfg.url)
            self.mav = mavlink.MAVLink(_PipeFile(self._pipe), srcSystem=cfg.system_id,
                                       srcComponent=cfg.component_id)
        else:
            self.conn = _open(cfg)
            self.mav = self.conn.mav
        self.mav.robust_parsing = True
        if key is not None:
            self._setup_signing(key)

    def _setup_signing(self, key: bytes) -> None:
        """MAVLink 2 signing as pymavlink's mavfile.setup_signing: timestamp in 10 us since 2015."""
        s = self.mav.signing
        s.secret_key, s.sign_outgoing, s.link_id = key, True, self.cfg.signing_link_id
        s.timestamp = int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)

    @property
    def inproc(self) -> bool:
        return self._pipe is not None

    # -- sending --------------------------------------------------------------------------
    def send(self, msg: Any) -> bool:
        """Pack and write one message (any thread); False if the write failed (counted)."""
        with self._tx:
            try:
                self.mav.send(msg)
            except Exception as e:  # a closed socket, a full serial buffer
                self.errors += 1
                _rlog.warning("send", "MAVLink send failed: %r", e)
                return False
        self.sent += 1
        return True

    def tick(self, now_ns: int, timesync_period_s: float = 0.0) -> None:
        """The periodic messages (called from the node's stream timer): our HEARTBEAT every
        heartbeat_period_s, a TIMESYNC request every timesync_period_s (0: none) [s]."""
        if now_ns >= self._next_hb_ns:
            self._next_hb_ns = now_ns + int(self.cfg.heartbeat_period_s * 1e9)
            self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                        mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                        mavlink.MAV_STATE_ACTIVE, 3))
        if timesync_period_s > 0 and now_ns >= self._next_timesync_ns and self.timesync_request(now_ns):
            self._next_timesync_ns = now_ns + int(timesync_period_s * 1e9)

    def send_attitude_target(self, sp: MavSetpoint, now_ns: int) -> bool:
        """SET_ATTITUDE_TARGET: q (w, x, y, z) body FRD -> NED, thrust, type_mask; body
        rates 0 (ignored by the mask); time_boot_ms since this link opened."""
        ap = self.autopilot
        if ap is None:
            return False
        boot_ms = ((now_ns - self._t0_ns) // 1_000_000) & 0xFFFFFFFF
        return self.send(mavlink.MAVLink_set_attitude_target_message(
            boot_ms, ap.system_id, ap.component_id, sp.type_mask, list(sp.q_wxyz), 0.0, 0.0, 0.0, sp.thrust))

    def send_command(self, p: Pending) -> bool:
        """COMMAND_LONG of a tracked command, with its confirmation count (command protocol)."""
        ap = self.autopilot
        if ap is None:
            return False
        return self.send(mavlink.MAVLink_command_long_message(ap.system_id, ap.component_id, p.cmd.command,
                                                              p.confirmation, *p.cmd.params))

    def param_get(self, name: str) -> bool:
        """PARAM_REQUEST_READ by name (param_index -1); the answer is a PARAM_VALUE."""
        ap = self.autopilot
        if ap is None:
            return False
        return self.send(mavlink.MAVLink_param_request_read_message(ap.system_id, ap.component_id,
                                                                    name.encode(), -1))

    def param_set(self, name: str, value: float, mav_param_type: int) -> bool:
        """PARAM_SET; the autopilot echoes the new value in a PARAM_VALUE."""
        ap = self.autopilot
        if ap is None:
            return False
        return self.send(mavlink.MAVLink_param_set_message(ap.system_id, ap.component_id, name.encode(),
                                                           float(value), mav_param_type))

    def send_param(self, out: ParamOut) -> bool:
        """A parameter-sync request (bridge.param_sync): a write or a read."""
        if isinstance(out, ParamWrite):
            return self.param_set(out.name, out.value, out.mav_param_type)
        return self.param_get(out.name)

    def timesync_request(self, now_ns: int) -> bool:
        """TIMESYNC tc1 = 0, ts1 = our time [ns]: the autopilot answers with its own tc1."""
        if self.autopilot is None:
            return False
        return self.send(mavlink.MAVLink_timesync_message(0, int(now_ns)))

    @property
    def signing_rejects(self) -> int:
        s = self.mav.signing
        return int(s.reject_count + s.badsig_count)

    # -- receiving ------------------------------------------------------------------------
    def start(self, input_queue: InputQueue) -> None:
        """Wire reception into the node: ``input_queue(callback, maxlen, on_drop)`` -> push."""
        if self._pipe is not None:
            self._pipe.set_receiver(input_queue(self._feed, maxlen=RX_QUEUE, on_drop=self._count_drop))
            return
        push = input_queue(self._dispatch, maxlen=RX_QUEUE, on_drop=self._count_drop)
        self._thread = threading.Thread(target=self._run, args=(push,), name="mavlink-rx", daemon=True)
        self._thread.start()

    def _dispatch(self, item: tuple[Any, int]) -> None:
        """A (message, arrival_ns) from the receive thread, on the worker (a handler failure
        is the node's callback error)."""
        self.on_message(*item)

    def _count_drop(self, *_: Any) -> None:
        self.dropped += 1

    def _feed(self, data: bytes) -> None:
        """Bytes from the pipe (on the worker): parse, then handle each message now."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises on some malformed input
            self.errors += 1
            _rlog.warning("recv", "MAVLink parse error: %r", e)
            return
        for m in msgs:
            if self._accept(m):
                self._deliver(m, self.clock.now_ns())

    def _deliver(self, m: Any, arrival_ns: int) -> None:
        """One parsed pipe message to the node; a failure is counted in ``handler_errors``
        and does not lose the rest of the chunk."""
        try:
            self.on_message(m, arrival_ns)
        except Exception as e:
            self.handler_errors += 1
            _rlog.error("cb", "MAVLink message handler failed on %s: %r", m.get_type(), e)

    def _run(self, push: Callable[[Any], None]) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=RECV_TIMEOUT_S)
            except Exception as e:  # pymavlink raises on some malformed input or a dead socket
                self.errors += 1
                _rlog.warning("recv", "MAVLink receive error: %r", e)
                time.sleep(0.01)
                continue
            if m is not None and self._accept(m):
                push((m, self.clock.now_ns()))

    def _accept(self, m: Any) -> bool:
        """Count; discover; answer TIMESYNC requests; True if the node wants the message."""
        kind = m.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
            return False
        if kind.startswith("UNKNOWN_"):
            self.unknown += 1
            return False
        self.received += 1
        if kind == "HEARTBEAT":
            self._discover(m)
        elif kind == "TIMESYNC" and m.tc1 == 0:  # the autopilot's request: answer at once
            self.send(mavlink.MAVLink_timesync_message(self.clock.now_ns(), m.ts1))
            return False
        return self.wanted is None or kind in self.wanted

    def _discover(self, m: Any) -> None:
        if self.autopilot is not None or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return
        self.autopilot = Autopilot(m.get_srcSystem(), m.get_srcComponent(), personality_of(m.autopilot),
                                   int(m.type))
        if self.conn is not None:
            self.conn.target_system = self.autopilot.system_id
            self.conn.target_component = self.autopilot.component_id
        log.info("autopilot found: %s (system %d component %d, MAV_TYPE %d)", self.autopilot.personality,
                 self.autopilot.system_id, self.autopilot.component_id, m.type)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        try:
            (self._pipe or self.conn).close()
        except Exception:
            pass


def _open_pipe(url: str) -> Any:
    """The companion end of the in-process pipe of an ``inproc:NAME`` URL."""
    try:
        return mavlink_pipe.endpoint(mavlink_pipe.parse_url(url) or "", "companion")
    except mavlink_pipe.PipeError as e:
        raise LinkError(f"cannot open MAVLink {url!r}: {e}") from None


def _open(cfg: LinkConfig) -> Any:
    device, baud = parse_url(cfg.url)
    try:
        kw = {"baud": baud} if baud else {}
        return mavutil.mavlink_connection(device, source_system=cfg.system_id, source_component=cfg.component_id,
                                          dialect="ardupilotmega", autoreconnect=True, **kw)
    except Exception as e:
        raise LinkError(f"cannot open MAVLink {cfg.url!r}: {e}") from None
