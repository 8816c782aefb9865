"""The link's transports (bridge/transport.py) on real loopback sockets and a real pty: a
write never blocks (a TCP peer that stops reading fills the bounded buffer and further
frames are dropped whole, counted), a TCP client reconnects from its read loop when the
server comes back, udpin answers nobody until it has a peer and then only that peer, the
tty carries bytes both ways. Mechanisms asserted, no wall-clock figure."""
from __future__ import annotations

import os
import socket

from bridge.transport import TX_BUFFER_BYTES, SerialTransport, TcpClient, UdpTransport
from tests.bridge.harness import wait_until


def _read_until(t, pred, timeout_s: float = 5.0) -> list:
    got: list = []

    def poll() -> bool:
        got.extend(t.read(0.01))
        return pred(got)

    wait_until(poll, timeout_s)
    return got


def test_a_tcp_peer_that_stops_reading_never_blocks_a_write():
    server = socket.create_server(("127.0.0.1", 0))
    t = TcpClient(f"tcp:127.0.0.1:{server.getsockname()[1]}")
    try:
        t.read(0.01)                                           # connects
        conn, _ = server.accept()
        assert t.connected
        frame = b"\xfd" + bytes(279)                           # a largest MAVLink 2 frame
        results: list[bool] = []
        while len(results) < 200_000 and (not results or results[-1]):
            results.append(t.write(frame))                     # until the kernel's and our buffer are full
        assert results[0] and not results[-1] and t.tx_dropped == 1
        assert TX_BUFFER_BYTES - len(frame) < len(t._out) <= TX_BUFFER_BYTES
        assert not t.write(frame) and t.tx_dropped == 2        # dropped whole, at once, again
        conn.close()
    finally:
        t.close()
        server.close()


def test_a_tcp_client_reconnects_when_the_server_returns_and_writes_fail_fast_meanwhile():
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    t = TcpClient(f"tcp:127.0.0.1:{port}")
    try:
        t.read(0.01)
        conn, _ = server.accept()
        assert t.connected and t.connects == 1
        conn.close()
        server.close()                                         # the autopilot went away
        _read_until(t, lambda _: not t.connected)
        assert not t.connected and not t.write(b"\xfd\x00") and t.tx_dropped == 1
        server = socket.create_server(("127.0.0.1", port))     # back (e.g. SITL restarted)
        _read_until(t, lambda _: t.connected, 10.0)
        conn, _ = server.accept()
        assert t.connects == 2 and t.write(b"ping")
        assert conn.recv(16) == b"ping"
        conn.sendall(b"pong")
        got = _read_until(t, lambda g: g)
        assert got[0][0] == b"pong"
        conn.close()
    finally:
        t.close()
        server.close()


def test_udpin_answers_nobody_before_its_peer_and_only_it_once_locked():
    t = UdpTransport("udpin:127.0.0.1:0")
    addr = t.sock.getsockname()
    a, b = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for s in (a, b):
            s.bind(("127.0.0.1", 0))
            s.settimeout(2.0)
        assert not t.write(b"hello") and t.unaddressed == 1
        a.sendto(b"from a", addr)
        got = _read_until(t, lambda g: g)
        t.lock(got[0][1])
        b.sendto(b"from b", addr)
        a.sendto(b"from a again", addr)
        got = _read_until(t, lambda g: g)
        assert [d for d, _ in got] == [b"from a again"] and t.foreign == 1
        assert t.write(b"reply") and a.recv(16) == b"reply"
        b.setblocking(False)
        try:
            b.recv(16)
            raise AssertionError("b got a datagram")
        except BlockingIOError:
            pass
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:                                                   # no SO_REUSEADDR: the port is ours
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(addr)
            raise AssertionError("a second socket bound the link's port")
        except OSError:
            pass
        finally:
            probe.close()
    finally:
        a.close()
        b.close()
        t.close()


def test_a_tty_link_carries_bytes_both_ways():
    master, slave = os.openpty()
    t = SerialTransport(os.ttyname(slave), 921600)
    try:
        t.read(0.01)
        assert t.connected and t.write(b"\xfd\x01\x02")
        assert os.read(master, 16) == b"\xfd\x01\x02"
        os.write(master, b"\xfd\x09")
        got = _read_until(t, lambda g: g)
        assert got[0][0] == b"\xfd\x09"
    finally:
        t.close()
        os.close(master)
        os.close(slave)
