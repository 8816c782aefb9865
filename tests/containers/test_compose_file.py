"""deploy/compose.yaml and the stack file its containers read (deploy/containers/stack.toml)
agree, without a container runtime: the stack file passes the launcher's full pre-start
check, every stack service has its container with the same command and arguments, the
containers find each other by name on one internal network, and the sim and the bridge
sign their MAVLink link with one key."""
from __future__ import annotations

from pathlib import Path

import yaml

from schemas.mavlink_protocol import signing_key
from schemas.stack import load_stack, load_toml_struct
from services.runtime.service_spec import check_stack
from services.sim.config import SimConfig

ROOT = Path(__file__).resolve().parents[2]
STACK = "deploy/containers/stack.toml"


def compose() -> dict:
    return yaml.safe_load((ROOT / "deploy" / "compose.yaml").read_text())


def test_the_container_stack_file_passes_the_pre_start_check() -> None:
    path = ROOT / STACK
    check_stack(load_stack(path), path)


def test_every_stack_service_is_a_container_running_its_command_with_its_arguments() -> None:
    services = compose()["services"]
    stack = load_stack(ROOT / STACK)
    assert set(services) == {s.name for s in stack.services}
    for spec in stack.services:
        command = services[spec.name]["command"]
        if spec.command == "router":
            assert command == ["router", *spec.args]
            continue
        sub = [spec.args[0]] if spec.command == "mpc" else []   # `mpc run`: a subcommand first
        rest = list(spec.args[len(sub):])
        assert command == [spec.command, *sub, "--stack", STACK, *rest], (spec.name, command)


def test_one_internal_network_and_peers_reach_the_router_by_name() -> None:
    c = compose()
    assert c["networks"] == {"bus": {"internal": True}}
    assert all(s["networks"] == ["bus"] for s in c["services"].values())
    assert load_stack(ROOT / STACK).zenoh.connect == ["tcp/router:7447"]
    assert c["services"]["router"]["command"][-1] == "tcp/0.0.0.0:7447"


def test_the_sim_and_the_bridge_sign_the_link_with_the_same_key() -> None:
    bridge = compose()["services"]["bridge"]
    mount, target = bridge["volumes"][0].split(":")[:2]
    assert bridge["command"][bridge["command"].index("--signing-key-file") + 1] == target
    sim = load_toml_struct(ROOT / "deploy" / "containers" / "sim.toml", SimConfig)
    assert signing_key(path=str(ROOT / "deploy" / mount)) == signing_key(sim.mavlink.signing_key)
