"""The companion stack's bus seen from another network (two Linux network namespaces on a
veth link, like a vehicle and a laptop on its Wi-Fi): the vehicle runs `contractflight up`
with a router on mutual TLS (deploy/zenoh/router-tls.json5) and the bridge, the "laptop"
scans every TCP port of the vehicle's address and sends `cmd bridge disarm force` with a
ground station's certificate (read-only) and with none. Only the router's TLS port
answers, and the command reaches neither the bus nor the bridge, while the same command
from the operator's identity on the vehicle is answered. Also the SITL stack: nothing of it
is reachable from outside. Skipped without root / iproute2."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from services.runtime.keys_cmd import make_keys
from tests.integration.test_netns import two_hosts  # noqa: F401,F811  (the fixture)
from tests.procs import stop

pytestmark = [pytest.mark.netns, pytest.mark.slow]  # stacks in network namespaces, in real time

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
LOCAL_PORT, REMOTE_PORT, MAV_PORT = 7447, 7448, 14640


@pytest.fixture
def vehicle_and_laptop(two_hosts):  # noqa: F811
    """(vehicle netns, laptop netns, vehicle address) on a veth pair (test_netns.two_hosts)."""
    if shutil.which("ss") is None:
        pytest.skip("needs ss (iproute2) to list the vehicle's sockets")
    return two_hosts


def _cf(ns: str, *args: str) -> list[str]:
    return ["ip", "netns", "exec", ns, sys.executable, "-m", "services.runtime.cli", *args]


def _spawn(ns: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, CF_LOG="INFO", PYTHONUNBUFFERED="1")
    return subprocess.Popen(_cf(ns, *args), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=DEPLOY.parent)


def _output(proc: subprocess.Popen) -> str:
    """All a _spawn'ed (stdout=PIPE, text) process printed; after it has stopped."""
    assert proc.stdout is not None
    return proc.stdout.read()


def _run(ns: str, *args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(_cf(ns, *args), capture_output=True, text=True, timeout=timeout_s, cwd=DEPLOY.parent)


def _listeners(ns: str) -> list[tuple[str, str, int]]:
    """(protocol, local address, port) of every listening TCP and bound UDP socket in ``ns``."""
    out = subprocess.run(["ip", "netns", "exec", ns, "ss", "-H", "-ltnu"], capture_output=True, text=True,
                         timeout=10, check=True).stdout
    rows = []
    for line in out.splitlines():
        proto, _state, _rq, _sq, local, *_ = line.split()
        host, _, port = local.rpartition(":")
        rows.append((proto, host.strip("[]").split("%")[0], int(port)))
    return rows


SCAN = textwrap.dedent("""
    import selectors, socket, sys
    host, open_ports = sys.argv[1], []
    for start in range(1, 65536, 1024):
        sel = selectors.DefaultSelector()
        for port in range(start, min(start + 1024, 65536)):
            s = socket.socket(); s.setblocking(False); s.connect_ex((host, port))
            sel.register(s, selectors.EVENT_WRITE, port)
        for key, _ in sel.select(timeout=2.0):
            if key.fileobj.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0:
                open_ports.append(key.data)
        for key in list(sel.get_map().values()):
            key.fileobj.close()
    print(" ".join(map(str, sorted(open_ports))))
""")


def _open_tcp_ports(ns: str, host: str) -> list[int]:
    r = subprocess.run(["ip", "netns", "exec", ns, sys.executable, "-c", SCAN, host],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return [int(p) for p in r.stdout.split()]


def _companion_stack(d: Path, addr: str) -> Path:
    keys = d / "keys"
    make_keys(keys, ["bridge"], [addr], days=2)
    stack = d / "companion.toml"
    stack.write_text(textwrap.dedent(f'''
        vehicle = "v1"
        [zenoh]
        mode = "client"
        connect = ["tls/127.0.0.1:{LOCAL_PORT}"]
        tls_dir = "{keys}"
        shm = false
        [[services]]
        name = "router"
        command = "router"
        args = ["--config-file", "deploy/zenoh/router-tls.json5", "--listen", "tls/127.0.0.1:{LOCAL_PORT}",
                "--listen", "tls/{addr}:{REMOTE_PORT}"]
        [[services]]
        name = "bridge"
        command = "bridge"
        config = "{DEPLOY / 'bridge.toml'}"
        args = ["--url", "udpin:127.0.0.1:{MAV_PORT}", "--signing-key-file", "{keys / 'mavlink-signing.key'}"]
    '''))
    return stack


def _laptop_stack(d: Path, addr: str, cert: str | None) -> Path:
    """The laptop's view: the vehicle's TLS port; ``cert``'s key presented as the operator
    (a ground station's real certificate, trusted CA), or no TLS at all (None)."""
    if cert is None:
        zenoh = f'mode = "client"\nconnect = ["tcp/{addr}:{REMOTE_PORT}"]\n'
    else:
        mine = d / f"laptop-{cert}"
        mine.mkdir(mode=0o700)
        shutil.copy(d / "keys" / "ca.pem", mine / "ca.pem")
        shutil.copy(d / "keys" / f"{cert}-key.pem", mine / "operator-key.pem")
        shutil.copy(d / "keys" / f"{cert}-cert.pem", mine / "operator-cert.pem")
        zenoh = f'mode = "client"\nconnect = ["tls/{addr}:{REMOTE_PORT}"]\ntls_dir = "{mine}"\n'
    stack = d / f"laptop-{cert}.toml"
    stack.write_text(f'vehicle = "v1"\n[zenoh]\n{zenoh}shm = false\n')
    return stack


def _wait_alive(ns: str, stack: Path, service: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    out = ""
    while time.monotonic() < deadline:
        r = _run(ns, "status", "--once", "--wait", "2", "--stack", str(stack))
        out = r.stdout + r.stderr
        if any(line.startswith(f"{service} ") and " yes " in line for line in out.splitlines()):
            return
        time.sleep(0.5)
    raise AssertionError(f"{service} never alive:\n{out}")


def test_from_another_network_only_the_routers_tls_port_answers_and_a_disarm_is_not_obeyed(
        vehicle_and_laptop, tmp_path):
    a, b, addr = vehicle_and_laptop
    stack = _companion_stack(tmp_path, addr)
    up = _spawn(a, "up", "--stack", str(stack), "--grace", "3")
    echo = None
    try:
        _wait_alive(a, stack, "bridge")
        listening = _listeners(a)
        outside = [(p, h, port) for p, h, port in listening if h not in ("127.0.0.1", "::1")]
        assert outside == [("tcp", addr, REMOTE_PORT)], listening
        assert _open_tcp_ports(b, addr) == [REMOTE_PORT]
        echo = _spawn(a, "echo", "cmd/bridge", "--json", "--stack", str(stack))
        time.sleep(2.0)
        for cert in ("gcs", None):       # a ground station's certificate; no certificate at all
            r = _run(b, "cmd", "bridge", "disarm", "force", "--timeout", "6",
                     "--stack", str(_laptop_stack(tmp_path, addr, cert)))
            assert r.returncode == 3 and "no reply" in r.stderr, (cert, r.stdout, r.stderr)
            assert "Traceback" not in r.stderr
        time.sleep(1.0)
        seen_before = echo.poll()
        ours = _run(a, "cmd", "bridge", "ping", "--timeout", "20", "--stack", str(stack))
        assert ours.returncode == 0 and "bridge ping: ok" in ours.stdout, ours.stdout + ours.stderr
        time.sleep(1.0)
    finally:
        if echo is not None:
            stop(echo)
        rc, _ = stop(up, timeout_s=20)
    echoed = [json.loads(line) for line in (_output(echo) if echo else "").splitlines()
              if line.startswith("{")]
    verbs = [e["msg"]["verb"] for e in echoed]
    assert seen_before is None and "ping" in verbs, verbs      # the observer saw the operator's
    assert "disarm" not in verbs, verbs                         # and never the laptop's command
    log = _output(up)
    assert rc == 0 and "NOT authenticated" not in log, log


def test_nothing_of_the_sitl_stack_is_reachable_from_another_network(vehicle_and_laptop, tmp_path):
    a, b, addr = vehicle_and_laptop
    stack = tmp_path / "sitl.toml"
    stack.write_text(textwrap.dedent(f'''
        vehicle = "v1"
        [zenoh]
        connect = ["tcp/127.0.0.1:{LOCAL_PORT}"]
        [[services]]
        name = "router"
        command = "router"
        args = ["--listen", "tcp/127.0.0.1:{LOCAL_PORT}"]
        [[services]]
        name = "bridge"
        command = "bridge"
        config = "{DEPLOY / 'bridge.toml'}"
        args = ["--url", "udpin:127.0.0.1:{MAV_PORT}"]
        [[services]]
        name = "pong"
        command = "selfcheck"
        args = ["--role", "pong"]
    '''))
    up = _spawn(a, "up", "--stack", str(stack), "--grace", "3")
    try:
        _wait_alive(a, stack, "bridge")
        listening = _listeners(a)
        assert len([1 for p, _, _ in listening if p == "tcp"]) >= 3, listening   # router + peers
        assert all(h in ("127.0.0.1", "::1") for _, h, _ in listening), listening
        assert _open_tcp_ports(b, addr) == []
        r = _run(b, "cmd", "bridge", "disarm", "force", "--timeout", "5", "--connect", f"tcp/{addr}:{LOCAL_PORT}")
        assert r.returncode == 3 and "Traceback" not in r.stderr, r.stdout + r.stderr
    finally:
        rc, _ = stop(up, timeout_s=20)
    log = _output(up)
    assert rc == 0, log
    assert sum("NOT authenticated" in line for line in log.splitlines()) == 1, log
