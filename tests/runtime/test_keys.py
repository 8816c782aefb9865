"""`contractflight keys DIR` (a real process, real openssl): the CA, one certificate per
identity signed by it with the identity's common name, the router's certificate naming
its addresses, the MAVLink signing key; permissions a reviewer accepts (keys 0600, DIR
0700, from creation), and never an overwrite."""
from __future__ import annotations

import stat
import subprocess
import sys
from pathlib import Path

from schemas.mavlink_protocol import signing_key
from services.runtime.keys_cmd import SIGNING_KEY_FILE

STACK = Path(__file__).resolve().parents[2] / "deploy" / "stacks" / "companion-px4.toml"


def _keys(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.runtime.cli", "keys", *args],
                          capture_output=True, text=True, timeout=120)


def _openssl(*args: str) -> str:
    r = subprocess.run(["openssl", *args], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    return r.stdout


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_keys_for_a_stack_make_every_identity_with_reviewed_permissions(tmp_path):
    d = tmp_path / "tls"
    r = _keys(str(d), "--stack", str(STACK), "--router-host", "192.168.1.10", "--days", "2")
    assert r.returncode == 0, r.stderr
    identities = ["router", "operator", "gcs", "bridge", "camera", "vo", "fusion", "mpc"]
    expected = {"ca.pem", "ca-key.pem", SIGNING_KEY_FILE} | {f"{i}-{k}.pem" for i in identities
                                                             for k in ("key", "cert")}
    assert {p.name for p in d.iterdir()} == expected       # no CSR, serial or extension file left
    assert _mode(d) == 0o700
    for p in d.iterdir():
        secret = p.name.endswith("-key.pem") or p.name == SIGNING_KEY_FILE
        assert _mode(p) == (0o600 if secret else 0o644), p.name
    for i in identities:
        cert = str(d / f"{i}-cert.pem")
        assert _openssl("verify", "-CAfile", str(d / "ca.pem"), cert).strip().endswith("OK")
        assert f"CN = {i}.contractflight" in _openssl("x509", "-in", cert, "-noout", "-subject")
    router = _openssl("x509", "-in", str(d / "router-cert.pem"), "-noout", "-ext", "subjectAltName")
    assert "IP Address:127.0.0.1" in router and "IP Address:192.168.1.10" in router
    assert len(signing_key(path=str(d / SIGNING_KEY_FILE))) == 32
    assert (d / SIGNING_KEY_FILE).read_text().strip() != ""


def test_keys_refuse_to_overwrite_and_leave_nothing_half_made(tmp_path):
    d = tmp_path / "tls"
    assert _keys(str(d), "--days", "2").returncode == 0
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    r = _keys(str(d))
    assert r.returncode == 2 and "refusing to overwrite keys" in r.stderr, r.stderr
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tls"]    # no staging folder left
    empty = tmp_path / "empty"
    empty.mkdir(mode=0o755)
    assert _keys(str(empty), "--days", "2").returncode == 0          # an empty directory is used
    assert _mode(empty) == 0o700
    bad = _keys(str(tmp_path / "x"), "--stack", str(tmp_path / "missing.toml"))
    assert bad.returncode == 2 and "no such file" in bad.stderr and not (tmp_path / "x").exists()
