"""The real-flight Zenoh configuration on loopback, with real processes: a
`contractflight router` run from deploy/zenoh/router-tls.json5 (only its certificate paths
and endpoints changed), a local node on its tcp side, and ground-station tools configured
from deploy/zenoh/gcs-client-tls.json5 on its TLS side. Mutual TLS admits only
certificates of our CA; access control by certificate common name lets only the ground
station see the vehicle, and only read. Certificates are made here with the `openssl`
command line (skipped without it)."""
from __future__ import annotations

import json
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh

from tests.procs import free_port, spawn, stop

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "zenoh"
TLS = "transport/link/tls/"
GCS_CN = "gcs.contractflight"
ROGUE_CN = "rogue.contractflight"
VEHICLE = "selfcheck"      # the vehicle `selfcheck --role pong` reports under
WAIT_S = 4.0               # how long each `status --once` collects [s]


def _openssl(d: Path, *args: str) -> None:
    r = subprocess.run(["openssl", *args], cwd=d, capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, f"openssl {' '.join(args)}:\n{r.stderr}"


def _leaf(d: Path, name: str, cn: str, ext: str) -> None:
    """P-256 key + certificate ``name-key.pem`` / ``name-cert.pem`` signed by ``ca.pem``."""
    (d / f"{name}.ext").write_text(ext)
    _openssl(d, "req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
             "-keyout", f"{name}-key.pem", "-out", f"{name}.csr", "-subj", f"/CN={cn}")
    _openssl(d, "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
             "-CAcreateserial", "-days", "2", "-sha256", "-extfile", f"{name}.ext",
             "-out", f"{name}-cert.pem")


def make_pki(d: Path) -> None:
    """A CA; the router's certificate (SAN 127.0.0.1 / localhost); client certificates of
    the same CA for the ground station (CN gcs.contractflight) and a rogue (another CN)."""
    _openssl(d, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
             "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "2", "-sha256",
             "-subj", "/CN=contractflight test CA", "-addext", "basicConstraints=critical,CA:TRUE",
             "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    leaf = "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\n"
    _leaf(d, "router", "router.contractflight", leaf + "extendedKeyUsage=serverAuth\n"
          "subjectAltName=IP:127.0.0.1,DNS:localhost,DNS:router.contractflight\n")
    for name, cn in (("gcs", GCS_CN), ("rogue", ROGUE_CN)):
        _leaf(d, name, cn, leaf + f"extendedKeyUsage=clientAuth\nsubjectAltName=DNS:{cn}\n")


def write_config(template: Path, out: Path, settings: dict[str, object]) -> Path:
    """The shipped ``template`` with only ``settings`` (zenoh config path -> value)
    replaced, written to ``out`` (zenoh validates every key on the way)."""
    conf = zenoh.Config.from_file(str(template))
    for key, value in settings.items():
        conf.insert_json5(key, json.dumps(value))
    out.write_text(str(conf))
    return out


def client_config(d: Path, tls_ep: str, cert: str | None) -> Path:
    """deploy/zenoh/gcs-client-tls.json5 aimed at ``tls_ep``, presenting client
    certificate ``cert`` ("gcs", "rogue"), or none at all (None)."""
    settings: dict[str, object] = {"connect/endpoints": [tls_ep],
                                   TLS + "root_ca_certificate": str(d / "ca.pem")}
    if cert is None:
        settings.update({TLS + "enable_mtls": False, TLS + "connect_private_key": None,
                         TLS + "connect_certificate": None})
    else:
        settings.update({TLS + "connect_private_key": str(d / f"{cert}-key.pem"),
                         TLS + "connect_certificate": str(d / f"{cert}-cert.pem")})
    return write_config(DEPLOY / "gcs-client-tls.json5", d / f"client-{cert or 'nocert'}.json5", settings)


def _read_until(proc: subprocess.Popen, marker: str, timeout_s: float = 15.0) -> None:
    seen: list[str] = []
    timer = threading.Timer(timeout_s, proc.kill)   # readline() would block past a hang
    timer.start()
    try:
        for line in proc.stdout:
            seen.append(line)
            if marker in line:
                return
    finally:
        timer.cancel()
    raise AssertionError(f"no {marker!r} from {proc.args}:\n{''.join(seen)}")


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """(pki dir, tls endpoint, tcp endpoint, {client: (exit code, output)}): the router and
    the pong node running, and one `status --once` per client, run side by side."""
    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command line to make the test certificates")
    d = tmp_path_factory.mktemp("pki")
    make_pki(d)
    tls_ep, tcp_ep = f"tls/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    router_conf = write_config(DEPLOY / "router-tls.json5", d / "router.json5", {
        "listen/endpoints": [tcp_ep, tls_ep],
        TLS + "root_ca_certificate": str(d / "ca.pem"),
        TLS + "listen_private_key": str(d / "router-key.pem"),
        TLS + "listen_certificate": str(d / "router-cert.pem")})
    router = spawn("router", "--vehicle", VEHICLE, env={"ZENOH_CONFIG": str(router_conf)})
    procs = [router]
    try:
        _read_until(router, "router ready")
        procs.append(spawn("selfcheck", "--role", "pong", "--connect", tcp_ep))
        tools = {c: spawn("status", "--once", "--wait", str(WAIT_S), "--vehicle", VEHICLE,
                          env={"ZENOH_CONFIG": str(client_config(d, tls_ep, c))})
                 for c in ("gcs", "rogue", None)}
        procs += tools.values()
        results = {}
        for c, p in tools.items():
            out = p.communicate(timeout=60)[0]
            results[c] = (p.returncode, out)
        yield d, tls_ep, tcp_ep, results
    finally:
        for p in reversed(procs):
            stop(p)


def _pong_rows(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith(f"{VEHICLE}-pong")]


def test_ground_station_certificate_connects_over_tls_and_sees_the_node_alive_and_running(flight):
    rc, out = flight[3]["gcs"]
    rows = _pong_rows(out)
    assert rc == 0 and rows, out
    assert " yes " in rows[0] and "running" in rows[0], out


def test_client_without_certificate_cannot_connect(flight):
    rc, out = flight[3][None]
    assert rc != 0, out
    assert "Unable to connect" in out and not _pong_rows(out), out


def test_certificate_of_our_ca_with_another_common_name_connects_but_receives_nothing(flight):
    rc, out = flight[3]["rogue"]
    assert rc == 0, out              # the TLS session opened: the CA signed it ...
    assert not _pong_rows(out) and "(no node seen yet)" in out, out   # ... but ACL denies
    assert _pong_rows(flight[3]["gcs"][1]), "the ground station saw the node in the same window"


def _session(settings: dict[str, object], conf_file: Path | None = None) -> zenoh.Session:
    conf = zenoh.Config.from_file(str(conf_file)) if conf_file else zenoh.Config()
    for key, value in {"scouting/multicast/enabled": False, **settings}.items():
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


def test_ground_station_cannot_publish_to_the_vehicle(flight):
    d, tls_ep, tcp_ep, _ = flight
    got: list[str] = []
    local = _session({"mode": "client", "connect/endpoints": [tcp_ep]})   # all via the router
    gcs = _session({}, client_config(d, tls_ep, "gcs"))
    try:
        sub = local.declare_subscriber(f"cf/{VEHICLE}/**", lambda s: got.append(str(s.key_expr)))
        t_end = time.monotonic() + 10.0
        while not any("/health/" in k for k in got) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert any("/health/" in k for k in got), "the local client gets the node's Health via the router"
        probe = f"cf/{VEHICLE}/cmd/selfcheck-pong"
        for _ in range(10):
            gcs.put(probe, b"land")
            time.sleep(0.1)
        time.sleep(0.5)
        assert probe not in got
        sub.undeclare()
    finally:
        gcs.close()
        local.close()
