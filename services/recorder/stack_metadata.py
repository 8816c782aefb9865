"""What a recording keeps of the stack it was made on (MCAP metadata records), and what is
read back from it: the MPC's config, whose reference trajectory the Foxglove views and the
flight report draw."""
from __future__ import annotations

import logging
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec

from schemas.stack import StackConfig

log = logging.getLogger(__name__)

Metadata = dict[str, dict[str, str]]


def stack_metadata(stack: StackConfig, stack_file: str | Path | None) -> dict[str, dict[str, str]]:
    """MCAP metadata records of the stack a recording was made on: ``stack`` (vehicle, clock,
    the stack as JSON, its file) and ``config/<service>`` (each service's config file and
    its TOML text, e.g. the MPC's reference and cost for the report)."""
    out = {"stack": {"vehicle": stack.vehicle, "clock": stack.clock, "stack": msgspec.json.encode(stack).decode(),
                     "stack_file": str(Path(stack_file).resolve()) if stack_file else ""}}
    for spec in stack.services:
        if spec.config and stack_file:
            path = (Path(stack_file).parent / spec.config).resolve()
            try:
                out[f"config/{spec.name}"] = {"path": str(path), "command": spec.command, "toml": path.read_text()}
            except OSError as e:
                log.warning("config of %s not recorded: %s", spec.name, e)
    return out


def mpc_config_of(metadata: Metadata) -> Any:
    """The MpcConfig recorded in ``config/mpc`` (None when the stack had no MPC config)."""
    from schemas.toml_io import convert
    from services.mpc.config import MpcConfig

    rec = metadata.get("config/mpc")
    if rec is None:
        return None
    return convert(tomllib.loads(rec["toml"]), MpcConfig, rec["path"], ValueError)


def reference_of(metadata: Metadata) -> Callable[[float], Any] | None:
    """The MPC's reference, [p, v] at t_s since its start (None without an MPC config, or
    when its trajectory file cannot be read: logged)."""
    from services.mpc.reference import load_trajectory

    try:
        cfg = mpc_config_of(metadata)
        return None if cfg is None else load_trajectory(cfg.trajectory).sample
    except (ValueError, OSError) as e:
        log.warning("no reference view: %s", e)
        return None
