"""The sim's MAVLink autopilot endpoint: pymavlink (MAVLink 2) over the links of
mavlink_links.py, answering like PX4 or ArduPilot (see autopilot.py for the rules).

Handled: HEARTBEAT (peer seen), COMMAND_LONG / COMMAND_INT (ARM_DISARM, DO_SET_MODE,
NAV_LAND, SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
REQUEST_AUTOPILOT_CAPABILITIES; every command gets a COMMAND_ACK, unknown ones
UNSUPPORTED), SET_MODE, SET_ATTITUDE_TARGET (type_mask: bits 0-2 ignore body rates,
bit 5 thrust_body given, bit 6 ignore thrust, bit 7 ignore attitude), PARAM_REQUEST_LIST /
PARAM_REQUEST_READ / PARAM_SET, TIMESYNC (tc1 = 0 requests get tc1 = our time in ns),
REQUEST_DATA_STREAM (ArduPilot only). Telemetry streams are per peer
(mavlink_streams.StreamSchedule), rates from mavlink_telemetry.DEFAULT_RATES_HZ until
SET_MESSAGE_INTERVAL changes them.
Signing (MAVLink 2): with a key (from ``signing_key_file``, never a command line) every
outgoing message is signed and incoming unsigned or badly signed messages are dropped (only
RADIO_STATUS may come unsigned), counted in ``rejected_unsigned``; the check is
schemas.mavlink_protocol.SignatureCheck (signature first, then the per-stream timestamp
window), so forged frames carrying the largest timestamp cannot lock the real peer out.
A UDP link locks to the first peer whose message passes (PX4's mavlink module on UDP);
datagrams from any other address are dropped, counted in ``foreign_dropped``.
Undecodable bytes are dropped and counted in ``bad_data``.
"""
from __future__ import annotations

import logging
import math
import struct
import time

import msgspec
from pymavlink.dialects.v20 import ardupilotmega as mav

from schemas import mavlink_wire
from schemas.mavlink_protocol import (
    TYPEMASK_ATTITUDE_IGNORE,
    TYPEMASK_BODY_PITCH_RATE_IGNORE,
    TYPEMASK_BODY_ROLL_RATE_IGNORE,
    TYPEMASK_BODY_YAW_RATE_IGNORE,
    TYPEMASK_THROTTLE_IGNORE,
    TYPEMASK_THRUST_BODY_SET,
    enable_signing,
    signing_key,
)
from services.runtime.ratelog import RateLimitedLog
from services.sim import mavlink_telemetry as tel
from services.sim.mavlink_streams import StreamSchedule
from services.sim.simulator import Simulator

log = logging.getLogger(__name__)
_rlog = RateLimitedLog(log, 1.0)

FORCE_DISARM_MAGIC = 21196
MAX_PACKETS_PER_POLL = 500
_RATE_IGNORE = (TYPEMASK_BODY_ROLL_RATE_IGNORE, TYPEMASK_BODY_PITCH_RATE_IGNORE, TYPEMASK_BODY_YAW_RATE_IGNORE)
_RATE_BITS = _RATE_IGNORE[0] | _RATE_IGNORE[1] | _RATE_IGNORE[2]


class EndpointConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """system_id / component_id of the autopilot. signing_key_file: file holding the key as
    64 hex chars (32 bytes) or any passphrase (SHA-256 of it, as MAVProxy's ``signing setup``
    does); signing_key: the same text inline in a config file (never on a command line);
    both "" = unsigned. signing_link_id: our link id in signatures."""

    system_id: int = 1
    component_id: int = 1
    signing_key: str = ""
    signing_key_file: str = ""
    signing_link_id: int = 0


class MavlinkEndpoint:
    """``poll()`` handles every pending packet; ``send_due()`` sends due telemetry.
    Both act at the simulator's current time (sim.now_ns)."""

    def __init__(self, sim: Simulator, links: list, cfg: EndpointConfig | None = None) -> None:
        self.sim = sim
        self.links = links
        self.cfg = cfg or EndpointConfig()
        self._key = _key_of(self.cfg)
        self.received = 0
        self.bad_data = 0
        self.rejected_unsigned = 0
        self.ignored = 0
        self.foreign_dropped = 0         # UDP datagrams from an address other than the locked peer's
        self.overflow = 0                # packets beyond MAX_PACKETS_PER_POLL in one poll, dropped
        self.handler_errors = 0          # messages whose handler raised (the node raises a health flag)
        self.thrust_body_unreadable = 0
        self._handlers = {
            "COMMAND_LONG": self._on_command_long, "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode, "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "PARAM_REQUEST_LIST": self._on_param_list, "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set, "TIMESYNC": self._on_timesync,
            "REQUEST_DATA_STREAM": self._on_request_data_stream, "HEARTBEAT": lambda m, p: None,
        }

    # -- per-peer parser and schedule -----------------------------------------------------
    def _parser(self, peer) -> mav.MAVLink:
        if peer.parser is None:
            p = mav.MAVLink(None, srcSystem=self.cfg.system_id, srcComponent=self.cfg.component_id)
            p.robust_parsing = True
            if self._key is not None:
                enable_signing(p, self._key, self.cfg.signing_link_id, time.time())
                p.signing.allow_unsigned_callback = lambda _m, msg_id: msg_id == mav.MAVLINK_MSG_ID_RADIO_STATUS
            peer.parser = p
            peer.state = StreamSchedule(tel.DEFAULT_RATES_HZ, self.sim.now_ns)
        return peer.parser

    def _reply(self, lp: tuple, msg) -> None:
        """Send msg to the (link, peer) a message came from."""
        self._send(lp[0], lp[1], msg)

    def _send(self, link, peer, msg) -> None:
        if msg is None or peer.address is None:
            return
        link.send(peer, mavlink_wire.pack(msg, self._parser(peer)))

    # -- receive ----------------------------------------------------------------------------
    def poll(self) -> int:
        """Read and handle everything pending on every link; returns messages handled."""
        n = 0
        for link in self.links:
            packets = link.receive()
            if len(packets) > MAX_PACKETS_PER_POLL:   # a flood: the excess is dropped, counted
                self.overflow += len(packets) - MAX_PACKETS_PER_POLL
                _rlog.warning("overflow", "%d MAVLink packets in one poll: %d dropped (%d so far)",
                              len(packets), len(packets) - MAX_PACKETS_PER_POLL, self.overflow)
            for peer, data, addr in packets[:MAX_PACKETS_PER_POLL]:
                n += self.handle_bytes(link, peer, data, addr)
        return n

    def handle_bytes(self, link, peer, data: bytes, addr=None) -> int:
        """Parse bytes that came from ``peer`` on ``link`` and handle every message in them, at
        sim.now_ns (the pushed path of in-process links; poll() uses it too). Returns messages."""
        if addr is not None and not link.accepts(peer, addr):
            self.foreign_dropped += 1
            _rlog.warning("foreign", "MAVLink from %s dropped: the link is locked to %s", addr, peer.address)
            return 0
        parser = self._parser(peer)
        datagram = link.kind in ("udp", "inproc")   # each datagram / pipe send holds whole messages
        if datagram:
            _start_datagram(parser)
        before = parser.signing.reject_count + parser.signing.badsig_count
        try:
            msgs = mavlink_wire.parse_chunk(parser, data) if datagram else parser.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises on some malformed input: drop it
            self.bad_data += 1
            _rlog.warning("parse", "undecodable MAVLink bytes dropped: %s", e)
            return 0
        self.rejected_unsigned += parser.signing.reject_count + parser.signing.badsig_count - before
        if addr is not None and any(_crc_checked(m) for m in msgs):
            link.adopt(peer, addr)
        for msg in msgs:
            self._dispatch(link, peer, msg)
        self.send_events()
        return len(msgs)

    def _dispatch(self, link, peer, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")).lower():
                return  # already counted in rejected_unsigned
            self.bad_data += 1
            return
        self.received += 1
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.cfg.system_id):
            self.ignored += 1
            return
        handler = self._handlers.get(kind)
        if handler is None:
            return
        try:
            handler(msg, (link, peer))
        except Exception as e:  # a handler bug or a well-framed message with bad fields: never fatal
            self.handler_errors += 1
            _rlog.error(f"handler/{kind}", "%s handler failed (%d so far): %r", kind, self.handler_errors, e)

    # -- setpoints ----------------------------------------------------------------------------
    def _on_attitude_target(self, m, lp) -> None:
        """SET_ATTITUDE_TARGET (common.xml ATTITUDE_TARGET_TYPEMASK): bit 7 ignores the
        attitude, bits 0-2 each body rate (used only without an attitude), bit 6 the thrust;
        bit 5 takes the thrust from thrust_body (z, FRD: -thrust). Applied now."""
        tm = int(m.type_mask)
        q = None if tm & TYPEMASK_ATTITUDE_IGNORE else tuple(float(c) for c in m.q)
        rates = None
        if q is None and (tm & _RATE_BITS) != _RATE_BITS:
            rates = tuple(0.0 if tm & bit else float(r) for bit, r in
                          zip(_RATE_IGNORE, (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate), strict=True))
        thrust = None if tm & TYPEMASK_THROTTLE_IGNORE else self._thrust_of(m, tm)
        self.sim.set_attitude_target_q(q, thrust, rates_radps=rates)

    def _thrust_of(self, m, tm: int) -> float:
        """thrust, or -thrust_body[2] with bit 5; a dialect without the thrust_body extension
        (pymavlink's) cannot read it: then the scalar thrust is used, and counted."""
        if tm & TYPEMASK_THRUST_BODY_SET:
            body = getattr(m, "thrust_body", None)
            if body is not None:
                return -float(body[2])
            self.thrust_body_unreadable += 1
            _rlog.warning("thrust_body", "SET_ATTITUDE_TARGET bit 5 (thrust_body) but this dialect has no "
                                         "thrust_body field: using thrust")
        return float(m.thrust)

    # -- commands -------------------------------------------------------------------------------
    def _on_command_long(self, m, lp) -> None:
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command(lp, m.command, params, m.get_srcSystem(), m.get_srcComponent())

    def _on_command_int(self, m, lp) -> None:
        params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command(lp, m.command, params, m.get_srcSystem(), m.get_srcComponent())

    def _command(self, lp, cmd: int, params, src_sys: int, src_comp: int) -> None:
        """Run a command and always answer it with a COMMAND_ACK (MAV_RESULT_FAILED if it raised).
        A NaN param is MAVLink's "unused / default": read as 0, as PX4's integer casts do."""
        p = tuple(0.0 if math.isnan(x) else float(x) for x in params)
        try:
            result, text = self._run_command(lp, int(cmd), p)
        except Exception as e:
            self.handler_errors += 1
            _rlog.error(f"command/{cmd}", "command %d failed: %r", cmd, e)
            result, text = mav.MAV_RESULT_FAILED, ""
        link, peer = lp
        self._send(link, peer, mav.MAVLink_command_ack_message(int(cmd), result, 0, 0, src_sys, src_comp))
        if text:
            self._statustext(lp, text, mav.MAV_SEVERITY_WARNING)

    def _run_command(self, lp, cmd: int, p) -> tuple[int, str]:
        """(MAV_RESULT, text for a STATUSTEXT or "")."""
        ap, now = self.sim.autopilot, self.sim.now_ns
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            res = ap.arm(now, p[0] > 0.5, force=int(p[1]) == FORCE_DISARM_MAGIC)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            res = ap.set_mode(now, ap.p.set_mode_custom(p[1], p[2]))
        elif cmd == mav.MAV_CMD_NAV_LAND:
            res = ap.land(now)
        elif cmd == mav.MAV_CMD_NAV_TAKEOFF:
            res = ap.takeoff(now, p[6] if math.isfinite(p[6]) and p[6] > 0 else None)
        elif cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(lp[1], int(p[0]), p[1]), ""
        elif cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            us = lp[1].state.interval_us(int(p[0])) if lp[1].state else -1
            self._reply(lp, mav.MAVLink_message_interval_message(int(p[0]), us))
            return mav.MAV_RESULT_ACCEPTED, ""
        elif cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(lp, int(p[0])), ""
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._reply(lp, tel.autopilot_version(self.sim))
            return mav.MAV_RESULT_ACCEPTED, ""
        else:
            return mav.MAV_RESULT_UNSUPPORTED, ""
        if res.accepted:
            return mav.MAV_RESULT_ACCEPTED, ""
        return (mav.MAV_RESULT_UNSUPPORTED if res.unsupported else mav.MAV_RESULT_DENIED), res.reason

    def _on_set_mode(self, m, lp) -> None:
        res = self.sim.autopilot.set_mode(self.sim.now_ns, int(m.custom_mode))
        result = mav.MAV_RESULT_ACCEPTED if res.accepted else mav.MAV_RESULT_DENIED
        self._reply(lp, mav.MAVLink_command_ack_message(mav.MAVLINK_MSG_ID_SET_MODE, result, 0, 0,
                                                        m.get_srcSystem(), m.get_srcComponent()))
        if not res.accepted:
            self._statustext(lp, res.reason, mav.MAV_SEVERITY_WARNING)

    # -- streams --------------------------------------------------------------------------------
    def _set_interval(self, peer, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stop, 0 default, > 0 the interval [us]."""
        if msg_id not in tel.BUILDERS or peer.state is None:
            return mav.MAV_RESULT_UNSUPPORTED
        peer.state.set_interval(msg_id, interval_us, self.sim.now_ns)
        return mav.MAV_RESULT_ACCEPTED

    def _request_message(self, lp, msg_id: int) -> int:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._reply(lp, tel.autopilot_version(self.sim))
        elif msg_id in tel.BUILDERS:
            self._reply(lp, tel.BUILDERS[msg_id](self.sim))
        else:
            return mav.MAV_RESULT_UNSUPPORTED
        return mav.MAV_RESULT_ACCEPTED

    _DATA_STREAMS = {
        mav.MAV_DATA_STREAM_RAW_SENSORS: (mav.MAVLINK_MSG_ID_HIGHRES_IMU,),
        mav.MAV_DATA_STREAM_EXTENDED_STATUS: (mav.MAVLINK_MSG_ID_SYS_STATUS, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
        mav.MAV_DATA_STREAM_POSITION: (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,),
        mav.MAV_DATA_STREAM_EXTRA1: (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
        mav.MAV_DATA_STREAM_EXTRA3: (mav.MAVLINK_MSG_ID_DISTANCE_SENSOR,),
    }

    def _on_request_data_stream(self, m, lp) -> None:
        """ArduPilot's legacy stream groups (PX4 ignores REQUEST_DATA_STREAM)."""
        if not self.sim.autopilot.p.legacy_data_streams:
            return
        if m.req_stream_id == mav.MAV_DATA_STREAM_ALL:
            ids = [i for g in self._DATA_STREAMS.values() for i in g]
        else:
            ids = list(self._DATA_STREAMS.get(m.req_stream_id, ()))
        for msg_id in ids:
            rate = float(m.req_message_rate)
            self._set_interval(lp[1], msg_id, 1e6 / rate if m.start_stop and rate > 0 else -1)

    def send_due(self) -> int:
        """Send every stream due on every peer, and the autopilot's new STATUSTEXTs."""
        now, sent, cache = self.sim.now_ns, 0, {}
        for link in self.links:
            for peer in link.peers():
                self._parser(peer)
                for msg_id in peer.state.take_due(now):
                    if msg_id not in cache:
                        cache[msg_id] = tel.BUILDERS[msg_id](self.sim)
                    self._send(link, peer, cache[msg_id])
                    sent += 1
        self.send_events()
        return sent

    def send_events(self) -> None:
        """The autopilot's new STATUSTEXTs (mode changes, failsafes) to every peer."""
        events = self.sim.autopilot.events
        if not events:
            return
        texts, events[:] = list(events), []
        for link in self.links:
            for peer in link.peers():
                for text in texts:
                    self._statustext((link, peer), text, mav.MAV_SEVERITY_INFO)

    def next_due_ns(self) -> int | None:
        """The earliest instant a telemetry stream is due on any peer (None: no stream)."""
        due = None
        for link in self.links:
            for peer in link.peers():
                self._parser(peer)
                t = peer.state.next_due_ns()
                if t is not None and (due is None or t < due):
                    due = t
        return due

    def _statustext(self, lp, text: str, severity: int) -> None:
        self._reply(lp, mav.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))

    # -- parameters and time ----------------------------------------------------------------------
    def _param_value(self, name: str):
        store = self.sim.autopilot.params
        spec, value = store.specs[name], store[name]
        ptype = mav.MAV_PARAM_TYPE_INT32 if spec.kind == "int" else mav.MAV_PARAM_TYPE_REAL32
        if spec.kind == "int" and self.sim.autopilot.p.params_bytewise:
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]  # PX4 bytewise encoding
        names = store.names()
        return mav.MAVLink_param_value_message(name.encode(), value, ptype, len(names), names.index(name))

    def _on_param_list(self, m, lp) -> None:
        for name in self.sim.autopilot.params.names():
            self._reply(lp, self._param_value(name))

    def _on_param_read(self, m, lp) -> None:
        names = self.sim.autopilot.params.names()
        name = _param_name(m.param_id)
        if m.param_index >= 0:
            name = names[m.param_index] if m.param_index < len(names) else ""
        if name in names:
            self._reply(lp, self._param_value(name))

    def _on_param_set(self, m, lp) -> None:
        store = self.sim.autopilot.params
        name = _param_name(m.param_id)
        if name not in store.specs:
            self._statustext(lp, f"unknown parameter {name}", mav.MAV_SEVERITY_WARNING)
            return
        value = float(m.param_value)
        if store.specs[name].kind == "int" and self.sim.autopilot.p.params_bytewise:
            value = float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
        if not store.set(name, value):
            self._statustext(lp, f"{name}: value {value:g} refused", mav.MAV_SEVERITY_WARNING)
        self._reply(lp, self._param_value(name))  # echo the value now in force

    def _on_timesync(self, m, lp) -> None:
        if m.tc1 == 0:
            self._reply(lp, mav.MAVLink_timesync_message(self.sim.now_ns, m.ts1))


def _key_of(cfg: EndpointConfig) -> bytes | None:
    """The signing key of the config (its file, else its inline text), None = unsigned."""
    if cfg.signing_key_file:
        return signing_key(path=cfg.signing_key_file)
    return signing_key(cfg.signing_key) if cfg.signing_key else None


def _start_datagram(parser: mav.MAVLink) -> None:
    """A UDP datagram holds whole messages: drop any partial frame left by the previous one
    (a truncated datagram must not swallow the start of the next)."""
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mav.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


def _crc_checked(msg) -> bool:
    """A message whose CRC was checked against its id's CRC_EXTRA: the only kind that may lock
    a UDP link to its sender (PX4's parser drops a frame of an unknown id on its CRC). pymavlink
    hands out a frame of an unknown id as UNKNOWN_<id> without any check, so random bytes that
    hold 0xFD would lock the link to whoever sent them."""
    kind = msg.get_type()
    return kind != "BAD_DATA" and not kind.startswith("UNKNOWN")
