"""The SITL stack as containers under the real container runtime (`make test-containers`;
`make test` runs it when podman is installed): the image is built (`make image`: offline, on
a local Debian base when no registry answers), deploy/compose.yaml starts router, sim,
bridge, vo (truth-injected estimator), fusion and mpc each in its own container on an
internal container network; the test reaches the router at its container address.

In order, on one stack: it flies the hourglass (offboard, arm, take-off, the reference, land; the operator's
verbs go to the bridge)
and measures the tracking error; it flies again and kills the mpc container in flight (the
bridge fails safe); it restarts the router container (every node comes back); and a container
on another network cannot reach the bus while one on the stack's network can."""
from __future__ import annotations

import os
import time

import numpy as np
import pytest

from services.mpc.config import load_mpc_config
from services.mpc.reference import load_trajectory
from tests.containers.compose import ComposeStack, build_image, missing_tools
from tests.containers.observer import Observer, tracking_error_m

pytestmark = [
    pytest.mark.containers,
    pytest.mark.slow,
    pytest.mark.skipif(bool(missing_tools()), reason=missing_tools() or "-"),
    pytest.mark.timeout(1800),
]

SERVICES = ("sim", "bridge", "vo", "fusion", "mpc")
ZENOH_PORT = 7447


@pytest.fixture(scope="module")
def stack():
    build_image()
    s = ComposeStack(f"cftest{os.getpid()}")
    s.up()
    try:
        yield s
    finally:
        s.down()


def observe(stack: ComposeStack) -> Observer:
    return Observer(f"tcp/{stack.address('router')}:{ZENOH_PORT}")


def take_off(obs: Observer) -> None:
    """offboard, arm, take-off to the reference start (relayed by the bridge to the MPC);
    returns in the air."""
    assert obs.wait_until(lambda: (st := obs.last_status()) is not None and st.connected, 30.0), \
        "the bridge never reported the autopilot connected"
    for verb in ("offboard", "arm", "takeoff"):
        reply = obs.command("bridge", verb)
        assert reply is not None and reply.ok, (verb, reply)
    assert obs.wait_until(lambda: obs.altitude_m() > 0.9, 15.0), \
        f"altitude {obs.altitude_m():.2f} m, {obs.last_status()}"


def test_the_stack_flies_the_hourglass_as_containers_and_lands(stack: ComposeStack, capsys) -> None:
    reference = load_trajectory(load_mpc_config("deploy/mpc.toml").trajectory)
    with observe(stack) as obs:
        missing = obs.wait_alive(SERVICES, 120.0)
        assert not missing, {s: stack.logs(s)[-1500:] for s in missing}
        take_off(obs)
        time.sleep(1.0)
        start_ns = obs.truth[-1].stamp_ns
        n = len(obs.truth)
        reply = obs.command("bridge", "start")
        assert reply is not None and reply.ok, reply
        time.sleep(reference.duration_s + 1.0)
        t0_ns = obs.reference_start_ns(start_ns)
        assert t0_ns is not None, "the MPC never flew the reference"
        err = tracking_error_m(obs.truth_since(n), reference, t0_ns)
        status = obs.last_status()
        with capsys.disabled():  # the figures belong in the output of a green run too
            print(f"\ncontainerised hourglass: {err.size} truth samples, position error rms "
                  f"{np.sqrt(np.mean(err ** 2)) * 100:.1f} cm, max {err.max() * 100:.1f} cm, "
                  f"late setpoints {status.late_setpoints if status else '?'}")
        assert err.size > 0.8 * reference.duration_s * 50, err.size   # truth at 50 Hz throughout
        assert np.sqrt(np.mean(err ** 2)) < 0.10, np.sqrt(np.mean(err ** 2))
        assert err.max() < 0.30, err.max()
        assert status is not None and status.offboard and status.failsafe == "", status
        reply = obs.command("bridge", "land")
        assert reply is not None and reply.ok, reply
        assert obs.wait_until(lambda: obs.altitude_m() < 0.1, 20.0), f"altitude {obs.altitude_m():.2f} m"
        # landed means disarmed by the autopilot's land detector (PX4 COM_DISARM_LAND); a new
        # arm before that would be disarmed by it on the ground
        assert obs.wait_until(lambda: (st := obs.last_status()) is not None and not st.armed, 20.0), \
            obs.last_status()


def test_killing_the_mpc_container_in_flight_fails_safe(stack: ComposeStack) -> None:
    stack.restart("mpc")  # a fresh MPC (its reference has been flown)
    with observe(stack) as obs:
        assert obs.watcher.wait_for("mpc", True, 120.0), stack.logs("mpc")[-1500:]
        # the restart itself was a dead mpc; the bridge sees the new MPC's liveliness token
        # a little after this process does ("refused: mpc still lost" until then)
        replies: list = []

        def reset() -> bool:
            replies.append(obs.command("bridge", "reset_failsafe"))
            return replies[-1] is not None and replies[-1].ok
        assert obs.wait_until(reset, 15.0, period_s=0.5), replies[-1]
        take_off(obs)
        stack.kill("mpc")
        assert obs.wait_until(lambda: "mpc" in obs.failsafe(), 5.0), obs.last_status()
        n = len(obs.truth)
        time.sleep(3.0)
        descent = np.array([g.velocity_ned_mps[2] for g in obs.truth_since(n)])
        assert descent.size > 0 and descent.max() < 1.2, "a controlled descent, not a fall"
        assert obs.mode() in ("AUTO.LAND", "AUTO.LOITER", "POSCTL", "ALTCTL"), obs.last_status()
        assert obs.wait_until(lambda: obs.altitude_m() < 0.1, 20.0), f"altitude {obs.altitude_m():.2f} m"


def test_after_a_router_restart_every_node_comes_back(stack: ComposeStack) -> None:
    stack.start("mpc")
    with observe(stack) as obs:
        assert not obs.wait_alive(SERVICES, 120.0)
    stack.restart("router")  # its address may change: a new session finds it again
    with observe(stack) as obs:
        missing = obs.wait_alive(SERVICES, 60.0)
        assert not missing, {s: stack.logs(s)[-1500:] for s in missing}
        n = len(obs.truth)
        assert obs.wait_until(lambda: len(obs.truth) > n + 50, 10.0), "no truth through the new router"
        assert obs.wait_until(lambda: (st := obs.last_status()) is not None and st.connected, 10.0)
    assert stack.running() >= {"router", *SERVICES}


#: run in a container: try a TCP connection to each address, print "<address> reached" or why not
REACH = """
import socket
for address in {targets!r}:
    host, port = address.rsplit(":", 1)
    try:
        socket.create_connection((host, int(port)), timeout=3).close()
        print(address, "reached")
    except OSError as e:
        print(address, "unreachable:", type(e).__name__, e)
"""


def test_a_container_outside_the_stack_network_cannot_reach_the_bus(stack: ComposeStack) -> None:
    """By name, at the router's address (Zenoh) and at the sim's (MAVLink): from a container on
    the stack's network all three answer (the check itself works), from one on podman's
    default network none does."""
    targets = [f"router:{ZENOH_PORT}", f"{stack.address('router')}:{ZENOH_PORT}", f"{stack.address('sim')}:5760"]
    code = REACH.format(targets=targets)
    inside = stack.python_in(stack.network, code)
    outside = stack.python_in("podman", code)
    assert sum(line.endswith(" reached") for line in inside.stdout.splitlines()) == 3, inside.stdout + inside.stderr
    assert sum(" unreachable: " in line for line in outside.stdout.splitlines()) == 3, outside.stdout + outside.stderr
