"""Ground-station forwarding through the bridge, as MAVROS's ``gcs_url`` (issue 15):
QGroundControl or MAVProxy connected to ``link.gcs_url`` sees the autopilot, and what it
sends reaches the autopilot only if the rules below allow it.

To the ground station: every frame from the locked autopilot address, byte for byte (its
signature kept). From the ground station: each message is checked by ``GcsRules`` and, if
allowed, re-sent on the autopilot link with the ground station's own ids, signed like the
bridge's frames (MavLink.forward). The ground-station end follows the link's rules too:
``udpin`` answers the first peer whose HEARTBEAT it hears and nobody else, ``udpout`` its
address; signing as ``link.signing`` says, with the same key file.

The rule set (``GcsRules.verdict``), first match:

1. never, flying or not: what would change the bridge's own link to the autopilot, since the
   autopilot sees one link: REQUEST_DATA_STREAM and MAV_CMD_SET_MESSAGE_INTERVAL (the
   ground station gets the telemetry rates the bridge asked for);
2. while the stack flies (the vehicle armed, or in its attitude mode, or the bridge
   streaming setpoints): only the read-only protocol passes, READ_ONLY_MESSAGES (HEARTBEAT,
   parameter and mission reads, PING, TIMESYNC, ...) and COMMAND_LONG / COMMAND_INT of
   READ_ONLY_COMMANDS (message and capability requests); every control message
   (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*, RC_CHANNELS_OVERRIDE, MANUAL_CONTROL, ...),
   arming, mode change, PARAM_SET, mission upload and every other command is dropped,
   unless named in ``link.gcs_allow_while_flying`` (a message name, or a MAV_CMD name such
   as ``MAV_CMD_NAV_LAND``);
3. otherwise (on the ground, not streaming): everything passes.

Each drop is counted by reason (``dropped``) and logged, rate-limited.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from bridge.config import LinkConfig
from bridge.link import INPROC_PREFIX, InputQueue, LinkError, MavLink, mavlink, needs_signing
from bridge.transport import Transport, TransportError, open_transport
from schemas.mavlink_protocol import SigningKeyError, enable_signing, signing_key
from services.runtime.ratelog import RateLimitedLog

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 2.0)

RECV_TIMEOUT_S = 0.05
RX_QUEUE = 1024

#: messages that only read from the autopilot (rule 2)
READ_ONLY_MESSAGES = frozenset({
    "HEARTBEAT", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
    "MISSION_REQUEST", "MISSION_ACK", "PING", "TIMESYNC", "SYSTEM_TIME", "AUTOPILOT_VERSION_REQUEST",
    "LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "RADIO_STATUS", "STATUSTEXT"})
#: commands that only read (rule 2)
READ_ONLY_COMMANDS = frozenset({
    mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, mavlink.MAV_CMD_GET_HOME_POSITION,
    mavlink.MAV_CMD_REQUEST_CAMERA_INFORMATION, mavlink.MAV_CMD_REQUEST_FLIGHT_INFORMATION})
#: what changes the bridge's own telemetry rates (rule 1)
RATE_MESSAGES = frozenset({"REQUEST_DATA_STREAM"})
RATE_COMMANDS = frozenset({mavlink.MAV_CMD_SET_MESSAGE_INTERVAL})
COMMAND_MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT"})


def command_name(command: int) -> str:
    """The MAV_CMD name of a command id (``MAV_CMD_<n>`` when the dialect lacks it)."""
    entry = mavlink.enums["MAV_CMD"].get(int(command))
    return entry.name if entry is not None else f"MAV_CMD_{int(command)}"


class GcsRules:
    """The rule set of the module doc (core: a message and the flying state in, a verdict out)."""

    def __init__(self, allow_while_flying: list[str]) -> None:
        self.allow = frozenset(allow_while_flying)

    def verdict(self, m: Any, flying: bool) -> str:
        """"" when ``m`` may go to the autopilot, else why not."""
        kind = m.get_type()
        cmd = int(m.command) if kind in COMMAND_MESSAGES else None
        if kind in RATE_MESSAGES or cmd in RATE_COMMANDS:
            return f"{command_name(cmd) if cmd is not None else kind}: the bridge's link rates"
        if not flying:
            return ""
        if cmd is not None:
            name = command_name(cmd)
            return "" if cmd in READ_ONLY_COMMANDS or name in self.allow else f"{name} while the stack flies"
        return "" if kind in READ_ONLY_MESSAGES or kind in self.allow else f"{kind} while the stack flies"


class GcsForward:
    """See the module doc. ``flying()`` says whether the stack flies now."""

    def __init__(self, cfg: LinkConfig, link: MavLink, flying: Callable[[], bool]) -> None:
        if cfg.gcs_url.startswith(INPROC_PREFIX):
            raise LinkError(f"link.gcs_url {cfg.gcs_url!r}: a ground station needs a socket or serial URL")
        self.link, self.flying, self.rules = link, flying, GcsRules(cfg.gcs_allow_while_flying)
        try:
            self.transport: Transport = open_transport(cfg.gcs_url)
        except TransportError as e:
            raise LinkError(f"link.gcs_url: {e}") from None
        self.mav = mavlink.MAVLink(None, cfg.system_id, cfg.component_id)
        self.mav.robust_parsing = True
        self._sign(cfg)
        self.forwarded = self.to_gcs = self.bad_data = 0
        self.dropped: Counter[str] = Counter()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        link.on_peer_frame = self.send_to_gcs

    def _sign(self, cfg: LinkConfig) -> None:
        must = cfg.signing == "on" or (cfg.signing == "auto" and needs_signing(cfg.gcs_url))
        if cfg.signing == "off" or not must:
            return
        if not cfg.signing_key_file:
            self.transport.close()
            raise LinkError(f"link.gcs_url {cfg.gcs_url!r} is not loopback: signing is required and "
                            "link.signing_key_file is empty")
        try:
            enable_signing(self.mav, signing_key(path=cfg.signing_key_file), cfg.signing_link_id, time.time())
        except SigningKeyError as e:
            self.transport.close()
            raise LinkError(str(e)) from None

    @classmethod
    def open(cls, cfg: LinkConfig, link: MavLink, input_queue: InputQueue,
             flying: Callable[[], bool]) -> GcsForward | None:
        """The forwarder of ``cfg.gcs_url`` started on the node's input queue (None if unset)."""
        if not cfg.gcs_url:
            return None
        fwd = cls(cfg, link, flying)
        fwd.start(input_queue)
        log.info("ground-station forwarding on %s", cfg.gcs_url)
        return fwd

    def start(self, input_queue: InputQueue) -> None:
        push = input_queue(self.on_chunk, maxlen=RX_QUEUE, on_drop=lambda *_: self.dropped.update(["rx_queue"]))
        self._thread = threading.Thread(target=self._run, args=(push,), name="gcs-rx", daemon=True)
        self._thread.start()

    def _run(self, push: Callable[[Any], None]) -> None:
        while not self._stop.is_set():
            try:
                chunks = self.transport.read(RECV_TIMEOUT_S)
            except Exception as e:
                _rlog.warning("rx", "ground-station receive error: %r", e)
                time.sleep(0.05)
                continue
            for data, addr in chunks:
                push((data, addr))

    def send_to_gcs(self, m: Any) -> None:
        """An autopilot frame, as it came (the link's tap, on the worker)."""
        if self.transport.write(bytes(m.get_msgbuf())):
            self.to_gcs += 1

    def on_chunk(self, item: tuple[bytes, Any]) -> None:
        """Bytes from the ground station (on the worker): lock its address, check, forward."""
        data, addr = item
        for m in self.mav.parse_buffer(data) or []:
            kind = m.get_type()
            if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
                self.bad_data += 1
                continue
            if not self.transport.locked:
                if kind != "HEARTBEAT":
                    self.dropped["before_heartbeat"] += 1
                    continue
                self.transport.lock(addr)
                log.info("ground station at %s (system %d)", addr, m.get_srcSystem())
            why = self.rules.verdict(m, self.flying())
            if why:
                self.dropped[why] += 1
                _rlog.warning("drop", "ground-station message dropped: %s", why)
            elif self.link.forward(m):
                self.forwarded += 1

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.transport.close()
        self.link.on_peer_frame = None
