"""services/runtime/session.py: what a session listens on and how it joins, from the
stack's [zenoh] (the real zenoh.Config it builds, and a real session's sockets)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from schemas.stack import ZenohConfig
from services.runtime.session import SessionConfigError, build_config, is_loopback_endpoint, open_session


def _get(conf, key: str):
    return json.loads(conf.get_json(key))


def test_a_peer_listens_on_loopback_only_and_a_client_nowhere(monkeypatch):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    peer = build_config(ZenohConfig(connect=["tcp/127.0.0.1:7447"]))
    assert _get(peer, "mode") == "peer" and _get(peer, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    client = build_config(ZenohConfig(mode="client", connect=["tcp/127.0.0.1:7447"]))
    assert _get(client, "listen/endpoints") == []
    told = build_config(ZenohConfig(listen=["tcp/0.0.0.0:7448"]))     # a stack that says otherwise
    assert _get(told, "listen/endpoints") == ["tcp/0.0.0.0:7448"]


def test_a_peer_whose_router_is_on_another_host_joins_as_a_client(monkeypatch):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    conf = build_config(ZenohConfig(connect=["tcp/router:7447"]))
    assert _get(conf, "mode") == "client" and _get(conf, "listen/endpoints") == []
    assert _get(build_config(ZenohConfig(connect=["tcp/[::1]:7447"])), "mode") == "peer"
    assert _get(build_config(ZenohConfig(connect=["tcp/10.0.0.1:7447"], listen=["tcp/10.0.0.2:0"])),
                "mode") == "peer"
    assert [is_loopback_endpoint(e) for e in ("tls/localhost:1", "tcp/127.0.0.2:1", "tcp/10.0.0.1:1")] \
        == [True, True, False]


@pytest.mark.skipif(shutil.which("ss") is None, reason="needs ss (iproute2)")
def test_a_real_peer_session_has_no_socket_beyond_loopback(monkeypatch):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    with open_session(ZenohConfig(connect=["tcp/127.0.0.1:1"])):
        out = subprocess.run(["ss", "-H", "-ltnp"], capture_output=True, text=True, timeout=10).stdout
    mine = [line.split()[3] for line in out.splitlines() if f"pid={os.getpid()}," in line]
    assert mine and all(addr.startswith("127.0.0.1:") for addr in mine), mine


def test_tls_settings_name_the_identitys_files_and_a_missing_one_is_an_error(tmp_path: Path, monkeypatch):
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    for name in ("ca.pem", "mpc-key.pem", "mpc-cert.pem"):
        (tmp_path / name).write_text("x")
    conf = build_config(ZenohConfig(mode="client", connect=["tls/127.0.0.1:7447"], tls_dir=str(tmp_path)), "mpc")
    tls = _get(conf, "transport/link/tls")
    assert tls["connect_certificate"] == str(tmp_path / "mpc-cert.pem") and tls["enable_mtls"] is True
    with pytest.raises(SessionConfigError, match="no vo-key.pem for identity 'vo'"):
        build_config(ZenohConfig(mode="client", tls_dir=str(tmp_path)), "vo")
