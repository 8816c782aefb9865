"""A Zenoh session from the stack's ZenohConfig (DESIGN.md §4).

Precedence: a file named by the ZENOH_CONFIG environment variable is used as it is
(an operator's override wins over everything); otherwise ``config_file`` of the stack
(if any) is the base and the stack's mode / listen / connect / scouting / shm settings
are applied on top. Multicast scouting is off unless asked for: on one host peers
find each other through explicit endpoints (or a router and gossip).
"""
from __future__ import annotations

import json
import logging
import os

import zenoh

from schemas.resources import resolve
from schemas.stack import ZenohConfig

log = logging.getLogger(__name__)


class SessionConfigError(ValueError):
    """The Zenoh configuration cannot be built (names the setting)."""


def build_config(cfg: ZenohConfig) -> zenoh.Config:
    """zenoh.Config for ``cfg``, honouring ZENOH_CONFIG (see module doc)."""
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
    settings: dict[str, object] = {
        "mode": cfg.mode,
        "scouting/multicast/enabled": cfg.multicast_scouting,
        "transport/shared_memory/enabled": cfg.shm,
    }
    if cfg.low_latency:
        settings["transport/unicast/lowlatency"] = True
        settings["transport/unicast/qos/enabled"] = False
    if cfg.listen:
        settings["listen/endpoints"] = list(cfg.listen)
    if cfg.connect:
        settings["connect/endpoints"] = list(cfg.connect)
    for key, value in settings.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as e:
            raise SessionConfigError(f"zenoh setting {key}={value!r}: {e}") from None
    return conf


def open_session(cfg: ZenohConfig) -> zenoh.Session:
    """Open a session. The caller must close it (``with`` or ``.close()``): an unclosed
    zenoh-python 1.x session keeps the process from exiting."""
    conf = build_config(cfg)
    try:
        return zenoh.open(conf)
    except Exception as e:
        env_file = os.environ.get("ZENOH_CONFIG", "")
        origin = (f"ZENOH_CONFIG={env_file}" if env_file else
                  f"{cfg.mode}, listen={cfg.listen}, connect={cfg.connect}")
        raise SessionConfigError(f"cannot open zenoh session ({origin}): {e}") from None
