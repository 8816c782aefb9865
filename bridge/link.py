"""The MAVLink link (adapter): a byte transport from a URL (bridge/transport.py) or the
companion end of an in-process pipe, one pymavlink parser/packer (MAVLink 2), our HEARTBEAT
(MAV_TYPE_ONBOARD_CONTROLLER), the autopilot lock, signing, and the messages the bridge
sends (SET_ATTITUDE_TARGET, COMMAND_LONG, PARAM_REQUEST_READ / PARAM_SET, TIMESYNC), so no
other module builds a raw MAVLink message. Unknown and malformed messages are counted,
never fatal.

URLs: ``udpin:HOST:PORT`` (listen; PX4 SITL sends its offboard link to 14540),
``udpout:HOST:PORT``, ``tcp:HOST:PORT`` (ArduPilot SITL serves 5760), ``tcpin:HOST:PORT``,
a serial device ``/dev/ttyACM0:921600`` (``DEVICE:BAUD``; default baud 57600), or
``inproc:NAME``: the companion end of an in-process pipe (services/runtime/mavlink_pipe.py)
carrying the same MAVLink 2 bytes.

The lock (issue 10): the first HEARTBEAT of an autopilot (autopilot != MAV_AUTOPILOT_INVALID)
fixes its address and its (system, component). From then on datagrams from other addresses
are dropped by the transport (``transport.foreign``), messages of other (system, component)
are dropped here (``foreign_ids``), and everything we send goes to that address only. When
the locked peer is silent for ``connection_timeout_s`` the address is released, not the
ids: a HEARTBEAT with the same ids from another address (a restarted SITL) locks again.
Every (re)lock and every transport reconnect increases ``epoch``, which the session watches
to run discovery again. Before the lock nothing is sent and nothing is delivered.

Signing (``signing``, ``signing_key_file``): "auto" signs every link but loopback and
in-process ones, which sign only with a key file; a link that must sign and has no key is a
LinkError. The incoming check is schemas.mavlink_protocol.SignatureCheck (signature first,
then the per-stream timestamp window of the spec); our timestamp follows the wall clock.

Delivery: ``start(input_queue)`` takes the node's ``input_queue`` factory; every received
message reaches ``on_message(msg, arrival_ns)`` on the node's worker. A socket or tty has a
receive thread that pushes ``(bytes, address, arrival_ns)``; a pipe pushes its bytes. Both
are parsed here on the worker, in order, so a lockstep run is deterministic. Writes never
block (transport.py). Raw taps: ``tlog`` (bridge/tlog.py, opened from ``tlog_path``) gets
every frame from the locked peer and every frame we send; ``on_peer_frame`` (ground-station forwarding) gets each
frame from the locked address.
"""
from __future__ import annotations

import ipaddress
import logging
import os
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
from bridge.tlog import TlogWriter  # noqa: E402
from bridge.transport import Transport, TransportError, open_transport  # noqa: E402
from schemas.mavlink_protocol import (  # noqa: E402
    SignatureCheck,
    SigningKeyError,
    enable_signing,
    personality_of,
    signing_key,
    signing_timestamp,
)
from schemas.mavlink_wire import parse_chunk  # noqa: E402
from services.runtime import mavlink_pipe  # noqa: E402
from services.runtime.clock import Clock, WallClock  # noqa: E402
from services.runtime.ratelog import RateLimitedLog  # noqa: E402

mavutil.set_dialect("ardupilotmega")
mavlink = mavutil.mavlink
log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 1.0)

INPROC_PREFIX = "inproc:"
PIPE_ADDR = "inproc"
RECV_TIMEOUT_S = 0.02
#: bound of the node's queue of received chunks [items]
RX_QUEUE = 1024
#: MAV_COMP_ID_MISSIONPLANNER: the component of our ground-station identity HEARTBEAT
GCS_IDENTITY_COMPONENT = 190

#: Node.input_queue: (callback, maxlen, on_drop) -> a thread-safe push
InputQueue = Callable[..., Any]


class LinkError(RuntimeError):
    """A connection that cannot be opened (bad URL, device, or key file)."""


def parse_url(url: str) -> tuple[str, int | None]:
    """(device string, baud or None). Serial ``DEVICE:BAUD`` is split (default 57600)."""
    if url.startswith(INPROC_PREFIX) or url.split(":", 1)[0] in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        return url, None
    dev, _, baud = url.replace(",", ":").partition(":")
    if not dev:
        raise LinkError(f"cannot parse MAVLink URL {url!r}")
    return dev, int(baud) if baud.isdigit() else 57600


def needs_signing(url: str) -> bool:
    """signing = "auto": every link but in-process and loopback ones is a real link."""
    if url.startswith(INPROC_PREFIX):
        return False
    parts = url.split(":")
    if parts[0] not in ("udpin", "udpout", "udp", "tcp", "tcpin") or len(parts) < 3:
        return True                                             # serial: a real vehicle
    host = parts[1] or "0.0.0.0"
    if host == "localhost":
        return False
    try:
        return not ipaddress.ip_address(host).is_loopback       # 0.0.0.0 listens everywhere
    except ValueError:
        return True


class Autopilot:
    """The discovered autopilot: ids from its HEARTBEAT, personality from its type."""

    def __init__(self, system_id: int, component_id: int, personality: str, mav_type: int) -> None:
        self.system_id, self.component_id = system_id, component_id
        self.personality, self.mav_type = personality, mav_type


class _Writer:
    """What pymavlink writes packed frames to: the transport or pipe, and the tlog."""

    def __init__(self, link: MavLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        self.link._write(bytes(data))


class MavLink:
    """See the module doc. ``send*`` are thread-safe and never block; they return False
    (counted) when the write fails or no autopilot is locked yet."""

    def __init__(self, cfg: LinkConfig, on_message: Callable[[Any, int], None],
                 clock: Clock | None = None, wanted: frozenset[str] | None = None) -> None:
        self.cfg = cfg
        self.on_message = on_message
        self.clock = clock or WallClock()
        self.wanted = wanted
        self.autopilot: Autopilot | None = None
        self.received = self.bad_data = self.unknown = self.errors = self.sent = self.dropped = 0
        self.handler_errors = self.foreign_ids = self.unlocked_drops = self.tx_failed = 0
        self.epoch = 0
        self.tlog: Any = None
        self.on_peer_frame: Callable[[Any], None] | None = None
        self.flying: Callable[[], bool] = lambda: True   # the session says; until then: the strict rules
        self.gcs: Any = None
        self.last_peer_ns: int | None = None
        self._peer_addr: Any = None
        self._seen_connects = 0
        self._tx = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._next_hb_ns = self._next_timesync_ns = 0
        self._t0_ns = self.clock.now_ns()
        key = self._key(cfg)
        self.transport: Transport | None = None
        self._pipe: Any = None
        if cfg.url.startswith(INPROC_PREFIX):
            self._pipe = _open_pipe(cfg.url)
        else:
            try:
                self.transport = open_transport(cfg.url)
            except TransportError as e:
                raise LinkError(str(e)) from None
        self.mav = mavlink.MAVLink(_Writer(self), srcSystem=cfg.system_id, srcComponent=cfg.component_id)
        self.mav.robust_parsing = True
        self.signature_check: SignatureCheck | None = None
        if key is not None:
            self.signature_check = enable_signing(self.mav, key, cfg.signing_link_id, time.time())
        if cfg.tlog_path:
            try:
                self.tlog = TlogWriter(cfg.tlog_path)
            except OSError as e:
                self.close()
                raise LinkError(f"link.tlog_path {cfg.tlog_path!r}: {e}") from None

    @staticmethod
    def _key(cfg: LinkConfig) -> bytes | None:
        required = cfg.signing == "on" or (cfg.signing == "auto" and needs_signing(cfg.url))
        if cfg.signing == "off" or (not cfg.signing_key_file and not required):
            return None
        if not cfg.signing_key_file:
            raise LinkError(f"MAVLink {cfg.url!r} is a real link: signing is required (link.signing = "
                            f"{cfg.signing!r}) but link.signing_key_file is empty; give the key file "
                            "shared with the autopilot, or set link.signing = \"off\" knowingly")
        try:
            return signing_key(path=cfg.signing_key_file)
        except SigningKeyError as e:
            raise LinkError(str(e)) from None

    @property
    def inproc(self) -> bool:
        return self._pipe is not None

    @property
    def signed(self) -> bool:
        return self.signature_check is not None

    # -- sending --------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        ok = self._pipe.send(data) if self._pipe is not None else self.transport.write(data)  # type: ignore[union-attr]
        if ok is False:
            self.tx_failed += 1
            return
        if self.tlog is not None:
            self.tlog.write(data)

    def send(self, msg: Any) -> bool:
        """Pack and write one message (any thread, never blocks); False if not sent (counted;
        a ``udpin`` link has nobody to send to before the lock)."""
        with self._tx:
            before = self.tx_failed
            try:
                self.mav.send(msg)
            except Exception as e:  # a closed socket
                self.errors += 1
                _rlog.warning("send", "MAVLink send failed: %r", e)
                return False
            if self.tx_failed != before:
                return False
        self.sent += 1
        return True

    def forward(self, m: Any) -> bool:
        """Re-send a message from another component (the ground station) to the autopilot
        with its own system/component ids, signed like ours (bridge/gcs_forward.py)."""
        if self.autopilot is None:
            return False
        with self._tx:
            ids = self.mav.srcSystem, self.mav.srcComponent
            self.mav.srcSystem, self.mav.srcComponent = m.get_srcSystem(), m.get_srcComponent()
            try:
                before = self.tx_failed
                self.mav.send(m)
                ok = self.tx_failed == before
            except Exception as e:
                self.errors += 1
                _rlog.warning("fwd", "MAVLink forward failed: %r", e)
                ok = False
            finally:
                self.mav.srcSystem, self.mav.srcComponent = ids
        return ok

    def tick(self, now_ns: int, timesync_period_s: float = 0.0) -> None:
        """The periodic work (the node's stream timer): our HEARTBEAT every heartbeat_period_s
        (and the ground-station identity one for PX4's STATUSTEXTs), a TIMESYNC request every
        timesync_period_s (0: none) [s], the signing clock, the release of a silent peer."""
        self._release_if_silent(now_ns)
        if now_ns >= self._next_hb_ns:
            self._next_hb_ns = now_ns + int(self.cfg.heartbeat_period_s * 1e9)
            if self.signature_check is not None:
                s = self.mav.signing
                s.timestamp = max(int(s.timestamp), signing_timestamp(time.time()))
            self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                        mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                                        mavlink.MAV_STATE_ACTIVE, 3))
            if self.cfg.px4_gcs_heartbeat and self.autopilot is not None and self.autopilot.personality == "px4":
                self.forward(_gcs_identity_heartbeat(self.cfg.system_id))
        if timesync_period_s > 0 and now_ns >= self._next_timesync_ns and self.timesync_request(now_ns):
            self._next_timesync_ns = now_ns + int(timesync_period_s * 1e9)

    def _release_if_silent(self, now_ns: int) -> None:
        t = self.transport
        if (t is not None and t.locked and t.kind == "udpin" and self.last_peer_ns is not None
                and now_ns - self.last_peer_ns > self.cfg.connection_timeout_s * 1e9):
            t.unlock()
            self._peer_addr = None
            log.warning("autopilot silent for %.1f s: its address is released (its ids stay locked)",
                        (now_ns - self.last_peer_ns) / 1e9)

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

    @property
    def foreign(self) -> int:
        """Frames dropped by the lock: other addresses (transport) and other ids."""
        return self.foreign_ids + (self.transport.foreign if self.transport is not None else 0)

    # -- receiving ------------------------------------------------------------------------
    def start(self, input_queue: InputQueue) -> None:
        """Wire reception into the node: ``input_queue(callback, maxlen, on_drop)`` -> push;
        the ground-station forwarding of ``gcs_url`` starts here too (bridge/gcs_forward.py,
        asking ``flying()`` whether the stack flies)."""
        if self.cfg.gcs_url:
            from bridge.gcs_forward import GcsForward  # it builds on this module
            self.gcs = GcsForward.open(self.cfg, self, input_queue, self.flying)
        if self._pipe is not None:
            self._pipe.set_receiver(input_queue(self._feed, maxlen=RX_QUEUE, on_drop=self._count_drop))
            return
        push = input_queue(self._on_chunk, maxlen=RX_QUEUE, on_drop=self._count_drop)
        self._thread = threading.Thread(target=self._run, args=(push,), name="mavlink-rx", daemon=True)
        self._thread.start()

    def _count_drop(self, *_: Any) -> None:
        self.dropped += 1

    def _feed(self, data: bytes) -> None:
        """Bytes from the pipe, on the worker, at the current stack time."""
        self._on_chunk((data, PIPE_ADDR, self.clock.now_ns()))

    def _on_chunk(self, item: tuple[bytes, Any, int]) -> None:
        """(bytes, address, arrival_ns) on the worker: parse, then handle each message; a
        handler failure is counted in ``handler_errors`` and the rest is still delivered."""
        data, addr, arrival_ns = item
        try:
            msgs = parse_chunk(self.mav, data)
        except Exception as e:  # pymavlink raises on some malformed input
            self.errors += 1
            _rlog.warning("recv", "MAVLink parse error: %r", e)
            return
        for m in msgs:
            if not self._accept(m, addr, arrival_ns):
                continue
            try:
                self.on_message(m, arrival_ns)
            except Exception as e:
                self.handler_errors += 1
                _rlog.error("cb", "MAVLink message handler failed on %s: %r", m.get_type(), e)

    def _run(self, push: Callable[[Any], None]) -> None:
        assert self.transport is not None
        while not self._stop.is_set():
            try:
                chunks = self.transport.read(RECV_TIMEOUT_S)
            except Exception as e:  # a dead socket
                self.errors += 1
                _rlog.warning("recv", "MAVLink receive error: %r", e)
                time.sleep(0.01)
                continue
            now = self.clock.now_ns()
            for data, addr in chunks:
                push((data, addr, now))

    def _accept(self, m: Any, addr: Any, arrival_ns: int) -> bool:
        """Count; lock; tap; answer TIMESYNC requests; True if the node wants the message."""
        kind = m.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
            return False
        if kind.startswith("UNKNOWN_"):
            self.unknown += 1
            return False
        if not self._from_peer(m, kind, addr):
            return False
        self.last_peer_ns = arrival_ns
        if self.tlog is not None:
            self.tlog.write(m.get_msgbuf())
        if self.on_peer_frame is not None:
            self.on_peer_frame(m)
        ap = self.autopilot
        if ap is None or (m.get_srcSystem(), m.get_srcComponent()) != (ap.system_id, ap.component_id):
            self.foreign_ids += 1
            return False
        self.received += 1
        if kind == "TIMESYNC" and m.tc1 == 0:  # the autopilot's request: answer at once
            self.send(mavlink.MAVLink_timesync_message(self.clock.now_ns(), m.ts1))
            return False
        return self.wanted is None or kind in self.wanted

    def _from_peer(self, m: Any, kind: str, addr: Any) -> bool:
        """The lock rule (module doc): True for a frame from the locked address."""
        t = self.transport
        if t is not None and t.connects != self._seen_connects:      # a new TCP / tty connection
            self._seen_connects = t.connects
            self.epoch += 1
        if self._peer_addr is not None and addr == self._peer_addr:
            return True
        if kind != "HEARTBEAT" or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            self.unlocked_drops += 1
            return False
        ap = self.autopilot
        if ap is not None and (m.get_srcSystem(), m.get_srcComponent()) != (ap.system_id, ap.component_id):
            self.unlocked_drops += 1
            return False
        self._lock(m, addr)
        return True

    def _lock(self, m: Any, addr: Any) -> None:
        if self.autopilot is None:
            self.autopilot = Autopilot(m.get_srcSystem(), m.get_srcComponent(), personality_of(m.autopilot),
                                       int(m.type))
        self._peer_addr = addr
        if self.transport is not None:
            self.transport.lock(addr)
        self.epoch += 1
        ap = self.autopilot
        log.info("autopilot locked: %s (system %d component %d, MAV_TYPE %d) at %s, epoch %d", ap.personality,
                 ap.system_id, ap.component_id, m.type, addr, self.epoch)

    def close(self) -> None:
        if self.gcs is not None:
            self.gcs.close()
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        end: Any = self._pipe if self._pipe is not None else self.transport
        try:
            if end is not None:
                end.close()
        except Exception:
            pass
        if self.tlog is not None:
            self.tlog.close()


def _gcs_identity_heartbeat(system_id: int) -> Any:
    """A HEARTBEAT of MAV_TYPE_GCS from our system, component MAV_COMP_ID_MISSIONPLANNER:
    PX4 sends STATUSTEXT only on links where it has seen a ground station."""
    hb = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                           mavlink.MAV_STATE_ACTIVE, 3)
    hb._header = mavlink.MAVLink_header(hb.id, srcSystem=system_id, srcComponent=GCS_IDENTITY_COMPONENT)
    return hb


def _open_pipe(url: str) -> Any:
    """The companion end of the in-process pipe of an ``inproc:NAME`` URL."""
    try:
        return mavlink_pipe.endpoint(mavlink_pipe.parse_url(url) or "", "companion")
    except mavlink_pipe.PipeError as e:
        raise LinkError(f"cannot open MAVLink {url!r}: {e}") from None
