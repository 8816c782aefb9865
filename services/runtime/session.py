"""A Zenoh session from the stack's ZenohConfig (DESIGN.md §4).

Precedence: a file named by the ZENOH_CONFIG environment variable is used as it is
(an operator's override wins over everything); otherwise ``config_file`` of the stack
(if any) is the base and the stack's mode / listen / connect / scouting / shm / TLS
settings are applied on top. Multicast scouting is off unless asked for: on one host peers
find each other through explicit endpoints (or a router and gossip).

Nothing listens beyond loopback unless the stack says so: a peer without ``listen``
listens on tcp/127.0.0.1 (a port the OS picks), a client nowhere. Zenoh's own default,
tcp/[::]:0, is every interface: each service reachable from any network, past the router
and its TLS / access control; and on a host with loopback only, such a peer advertises no
locator at all (Zenoh leaves loopback out when it expands [::]), so the peers that found
each other through the router's gossip could not connect, and no data flowed
(`selfcheck --via router` failed there). For the same reason a peer with no listen
endpoint whose router is on another host (a container, a laptop's tools) joins as a client.
"""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import zenoh

from schemas.resources import resolve
from schemas.stack import ZenohConfig

log = logging.getLogger(__name__)

#: where a peer listens unless its stack says otherwise: loopback, on a port the OS picks
PEER_LISTEN_DEFAULT = ("tcp/127.0.0.1:0",)
#: how long a client's open waits for its router (a router restarting) [ms]
CLIENT_CONNECT_TIMEOUT_MS = 10_000
#: Zenoh's transport-optimisation pool (non-SHM payloads >= 3 KiB copied into SHM for local
#: peers; Zenoh's default 16 MiB is resident in every process that makes it). The bus puts
#: frames in its own pool (services/runtime/bus.py); 1 MiB is room for the rest.
SHM_TRANSPORT_POOL_BYTES = 1 << 20
#: the identity of a tool without one of its own (read-only in the router's access control)
DEFAULT_IDENTITY = "gcs"
_TLS = "transport/link/tls/"


class SessionConfigError(ValueError):
    """The Zenoh configuration cannot be built (names the setting)."""


def default_listen(mode: str) -> list[str]:
    """Loopback for a peer, nothing for a client (see module doc); a router is always told."""
    return list(PEER_LISTEN_DEFAULT) if mode == "peer" else []


def is_loopback_endpoint(endpoint: str) -> bool:
    """tcp/127.0.0.1:7447, tls/[::1]:7447, tcp/localhost:7447 (a Zenoh endpoint's host part)."""
    host = endpoint.partition("/")[2].rpartition(":")[0].strip("[]").split("#")[0]
    return host == "localhost" or host.startswith("127.") or host == "::1"


def effective_mode(cfg: ZenohConfig) -> str:
    """The session's mode: a peer told no listen endpoint whose router is on another host
    joins as a client. Listening on its own loopback, no peer there could reach it, and the
    router does not forward between peers: all its traffic then goes through the router."""
    if (cfg.mode == "peer" and not cfg.listen and not cfg.config_file and cfg.connect
            and not all(is_loopback_endpoint(e) for e in cfg.connect)):
        return "client"
    return cfg.mode


def tls_settings(cfg: ZenohConfig, identity: str) -> dict[str, object]:
    """Mutual TLS from ``cfg.tls_dir`` (services/runtime/keys_cmd.py's layout): the CA,
    and ``identity``'s key and certificate, for listening (a router) or connecting."""
    if not cfg.tls_dir:
        return {}
    d = Path(cfg.tls_dir).expanduser().resolve()
    side = "listen" if cfg.mode == "router" else "connect"
    files = {"root_ca_certificate": d / "ca.pem", f"{side}_private_key": d / f"{identity}-key.pem",
             f"{side}_certificate": d / f"{identity}-cert.pem"}
    for what, path in files.items():
        if not path.is_file():
            raise SessionConfigError(f"zenoh.tls_dir={cfg.tls_dir}: no {path.name} for identity "
                                     f"{identity!r} ({what}; make them with `contractflight keys`)")
    settings: dict[str, object] = {_TLS + k: str(v) for k, v in files.items()}
    settings[_TLS + "enable_mtls"] = True
    settings[_TLS + "verify_name_on_connect"] = True
    return settings


def build_config(cfg: ZenohConfig, identity: str = DEFAULT_IDENTITY) -> zenoh.Config:
    """zenoh.Config for ``cfg`` as ``identity``, honouring ZENOH_CONFIG (see module doc)."""
    env_file = os.environ.get("ZENOH_CONFIG", "")
    if env_file:
        try:
            log.info("zenoh config from ZENOH_CONFIG=%s (stack settings ignored)", env_file)
            return zenoh.Config.from_file(str(resolve(env_file)))
        except Exception as e:  # zenoh raises its own ZError
            raise SessionConfigError(f"ZENOH_CONFIG={env_file}: {e}") from None
    try:
        conf = zenoh.Config.from_file(str(resolve(cfg.config_file))) if cfg.config_file else zenoh.Config()
    except Exception as e:
        raise SessionConfigError(f"zenoh.config_file={cfg.config_file}: {e}") from None
    mode = effective_mode(cfg)
    if mode != cfg.mode:
        log.info("no listen endpoint and a router on another host (%s): joining as a client",
                 ", ".join(cfg.connect))
    settings: dict[str, object] = {
        "mode": mode,
        "scouting/multicast/enabled": cfg.multicast_scouting,
        "transport/shared_memory/enabled": cfg.shm,
    }
    if cfg.shm and not cfg.config_file:   # Zenoh's own pool, touched whole when made
        settings["transport/shared_memory/transport_optimization/pool_size"] = SHM_TRANSPORT_POOL_BYTES
    if cfg.low_latency:
        settings["transport/unicast/lowlatency"] = True
        settings["transport/unicast/qos/enabled"] = False
    if cfg.listen or not cfg.config_file:
        settings["listen/endpoints"] = list(cfg.listen) or default_listen(mode)
    if cfg.connect:
        settings["connect/endpoints"] = list(cfg.connect)
    if mode == "client":   # wait for a router that is (re)starting, instead of failing at once
        settings["connect/timeout_ms"] = CLIENT_CONNECT_TIMEOUT_MS
    settings.update(tls_settings(cfg, identity))
    for key, value in settings.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as e:
            raise SessionConfigError(f"zenoh setting {key}={value!r}: {e}") from None
    return conf


def open_session(cfg: ZenohConfig, identity: str = DEFAULT_IDENTITY) -> zenoh.Session:
    """Open a session as ``identity`` (its certificate when the stack has ``tls_dir``).
    The caller must close it (``with`` or ``.close()``): an unclosed zenoh-python 1.x
    session keeps the process from exiting."""
    conf = build_config(cfg, identity)
    try:
        return zenoh.open(conf)
    except Exception as e:
        env_file = os.environ.get("ZENOH_CONFIG", "")
        origin = (f"ZENOH_CONFIG={env_file}" if env_file else
                  f"{cfg.mode}, listen={cfg.listen}, connect={cfg.connect}")
        raise SessionConfigError(f"cannot open zenoh session ({origin}): {e}") from None
