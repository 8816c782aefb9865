"""The companion stacks' bus on loopback, with real processes and real sessions: a
`contractflight router` run from deploy/zenoh/router-tls.json5 (only its endpoints given
on the command line, the certificates from the stack's zenoh.tls_dir), and Zenoh clients
over mutual TLS, each with a certificate made by `contractflight keys`. Access control by
certificate common name: only mpc publishes control/setpoint, only operator sends
commands (the bridge relays to cmd/mpc), every service publishes its telemetry, a ground
station only reads; a certificate of our CA with another name gets nothing through, and
no certificate (or another CA's) does not connect."""
from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from schemas.stack import ZenohConfig
from schemas.topics import TOPICS
from services.runtime.keys_cmd import make_keys
from services.runtime.session import SessionConfigError, open_session
from tests.procs import free_port, spawn, stop

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
VEHICLE = "tlsv"
SETTLE_S = 1.0       # declarations propagating through the router before the puts [s]
PUTS = 10            # each probe is put this many times, 50 ms apart


def _read_until(proc: subprocess.Popen, marker: str, timeout_s: float = 20.0) -> None:
    seen: list[str] = []
    timer = threading.Timer(timeout_s, proc.kill)   # readline() would block past a hang
    timer.start()
    assert proc.stdout is not None                  # started with stdout=PIPE
    try:
        for line in proc.stdout:
            seen.append(line)
            if marker in line:
                return
    finally:
        timer.cancel()
    raise AssertionError(f"no {marker!r} from {proc.args!r}:\n{''.join(seen)}")


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """(tls dir, tls endpoint) with the router running from router-tls.json5."""
    root = tmp_path_factory.mktemp("tls")
    d = root / "keys"
    make_keys(d, ["camera", "vo", "fusion", "mpc", "bridge", "intruder"], [], days=2)
    stack = root / "stack.toml"
    ep = f"tls/127.0.0.1:{free_port()}"
    stack.write_text(f'vehicle = "{VEHICLE}"\n[zenoh]\nmode = "client"\nconnect = ["{ep}"]\n'
                     f'tls_dir = "{d}"\nshm = false\n')
    router = spawn("router", "--config-file", str(DEPLOY / "router-tls.json5"), "--listen", ep,
                   "--stack", str(stack))
    try:
        _read_until(router, "router ready")
        yield d, ep
    finally:
        stop(router)


def _client(pki, identity: str) -> zenoh.Session:
    d, ep = pki
    return open_session(ZenohConfig(mode="client", connect=[ep], tls_dir=str(d), shm=False), identity)


def _reaches(pki, sender: str, suffix: str, receiver: str = "operator") -> bool:
    """Whether ``sender``'s puts on cf/<vehicle>/<suffix> reach ``receiver`` via the router."""
    got: list[str] = []
    key = f"cf/{VEHICLE}/{suffix}"
    with _client(pki, receiver) as rx, _client(pki, sender) as tx:
        sub = rx.declare_subscriber(key, lambda s: got.append(str(s.key_expr)))
        pub = tx.declare_publisher(key)
        time.sleep(SETTLE_S)
        for _ in range(PUTS):
            pub.put(b"probe")
            time.sleep(0.05)
        time.sleep(0.5)
        sub.undeclare()
    return bool(got)


@pytest.mark.slow  # a TLS router process and client sessions, in real time
def test_only_the_mpc_identity_publishes_setpoints(pki):
    assert _reaches(pki, "mpc", "control/setpoint", receiver="bridge")
    for intruder in ("vo", "fusion", "bridge", "operator", "gcs", "intruder"):
        assert not _reaches(pki, intruder, "control/setpoint", receiver="bridge"), intruder


@pytest.mark.slow  # a TLS router process and client sessions, in real time
def test_only_the_operator_identity_sends_commands_and_the_bridge_relays_to_the_mpc(pki):
    assert _reaches(pki, "operator", "cmd/bridge", receiver="bridge")
    for intruder in ("mpc", "vo", "gcs", "intruder", "bridge"):
        assert not _reaches(pki, intruder, "cmd/bridge", receiver="bridge"), intruder
    assert _reaches(pki, "bridge", "cmd/mpc", receiver="mpc")        # takeoff / start relayed
    assert not _reaches(pki, "vo", "cmd/mpc", receiver="mpc")


@pytest.mark.slow  # a TLS router process and client sessions, in real time
def test_services_publish_telemetry_and_replies_a_ground_station_only_reads(pki):
    assert _reaches(pki, "vo", "vo/estimate", receiver="gcs")
    assert _reaches(pki, "bridge", "cmd/bridge/reply", receiver="operator")
    assert not _reaches(pki, "gcs", "fcu/status", receiver="operator")
    assert not _reaches(pki, "intruder", "vo/estimate", receiver="gcs")


@pytest.mark.slow  # a TLS router process and client sessions, in real time
def test_the_router_is_seen_alive_by_a_ground_station(pki):
    with _client(pki, "gcs") as s:
        replies = list(s.liveliness().get(f"cf/{VEHICLE}/alive/*", timeout=5.0))
    keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
    assert f"cf/{VEHICLE}/alive/router" in keys, keys


@pytest.mark.slow  # a TLS router process and client sessions, in real time
def test_no_certificate_or_another_cas_certificate_does_not_connect(pki, tmp_path):
    d, ep = pki
    other = tmp_path / "other"
    make_keys(other, ["mpc"], [], days=2)
    (tmp_path / "mixed").mkdir()
    for name in ("mpc-key.pem", "mpc-cert.pem"):     # another CA's mpc, trusting our CA
        (tmp_path / "mixed" / name).write_bytes((other / name).read_bytes())
    (tmp_path / "mixed" / "ca.pem").write_bytes((d / "ca.pem").read_bytes())
    with pytest.raises(SessionConfigError, match="cannot open zenoh session"):
        open_session(ZenohConfig(mode="client", connect=[ep], tls_dir=str(tmp_path / "mixed")), "mpc")
    conf = zenoh.Config()
    for k, v in {"mode": "client", "connect/endpoints": [ep], "scouting/multicast/enabled": False,
                 "transport/link/tls/root_ca_certificate": str(d / "ca.pem")}.items():
        conf.insert_json5(k, json.dumps(v))
    with pytest.raises(Exception, match="Unable to connect"):
        zenoh.open(conf)


@pytest.mark.slow  # a TLS router process and client sessions, in real time
def test_a_missing_identity_is_a_clear_error(pki):
    with pytest.raises(SessionConfigError, match="no nobody-key.pem for identity 'nobody'"):
        _client(pki, "nobody")


def test_the_access_control_covers_every_registered_topic():
    """Every topic of schemas/topics.py is granted to exactly its publishers' rule."""
    acl = json.loads(str(zenoh.Config.from_file(str(DEPLOY / "router-tls.json5"))))["access_control"]
    rules = {r["id"]: r["key_exprs"] for r in acl["rules"]}
    special = {"control/setpoint": "publish-setpoint", "cmd/{service}": "send-commands"}
    for topic in TOPICS:
        key = zenoh.KeyExpr(topic.key(VEHICLE, "svc"))
        granted = [rid for rid in ("publish-telemetry", "publish-setpoint", "send-commands")
                   if any(zenoh.KeyExpr(k).intersects(key) for k in rules[rid])]
        assert granted == [special.get(topic.suffix, "publish-telemetry")], (topic.suffix, granted)


@pytest.mark.parametrize("name", ["companion-px4.toml", "companion-ardupilot.toml"])
def test_the_companion_stacks_are_tls_clients_of_an_access_controlled_router(name):
    """Every session a TLS client (nothing listens but the router), the router run from
    router-tls.json5 on tls/ endpoints only, the bridge given its signing key FILE, and the
    router and the bridge restarted when they die."""
    from schemas.stack import load_stack

    stack = load_stack(DEPLOY.parent / "stacks" / name)
    z = stack.zenoh
    assert z.mode == "client" and not z.listen and z.tls_dir
    assert z.connect and all(e.startswith("tls/") for e in z.connect)
    router = stack.service("router")
    assert router.args[:2] == ["--config-file", "deploy/zenoh/router-tls.json5"]
    listens = [router.args[i + 1] for i, a in enumerate(router.args) if a == "--listen"]
    assert listens and all(e.startswith("tls/") for e in listens)
    bridge = stack.service("bridge")
    key = bridge.args[bridge.args.index("--signing-key-file") + 1]
    assert key == f"{z.tls_dir}/mavlink-signing.key" and "--signing-key" not in bridge.args
    assert router.restarts() and bridge.restarts()
