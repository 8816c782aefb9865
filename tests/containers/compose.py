"""The stack of deploy/compose.yaml under the real container runtime (podman + podman-compose),
one compose project per test session, and what a test does to it: address, kill, start,
restart a service's container, run a command in a container outside the stack's network."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILE = ROOT / "deploy" / "compose.yaml"
IMAGE = "localhost/contractflight:latest"
#: the compose network's name inside the file
NETWORK = "bus"


def missing_tools() -> str:
    """Why the container tests cannot run here ("" = they can)."""
    absent = [tool for tool in ("podman", "podman-compose", "make") if shutil.which(tool) is None]
    if absent:
        return (f"{' and '.join(absent)} not installed: the stack is not run as containers here "
                "(apt-get install podman runc podman-compose debootstrap; .ci/run does it as root)")
    return ""


def podman_env() -> dict[str, str]:
    """The environment of every podman call: the repository's containers.conf (runc, no
    default ulimits) unless the caller chose a CONTAINERS_CONF of their own."""
    env = dict(os.environ)
    env.setdefault("CONTAINERS_CONF", str(ROOT / "deploy" / "containers.conf"))
    return env


def run(*argv: str, timeout_s: float = 120.0, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(argv, env=podman_env(), capture_output=True, text=True, timeout=timeout_s)
    if check and done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr[-3000:]}")
    return done


def build_image() -> None:
    """`make image`: the wheelhouse, the base (local Debian when no registry), the image."""
    run("make", "-C", str(ROOT), "--no-print-directory", "image", timeout_s=1500.0)


class ComposeStack:
    """deploy/compose.yaml as the compose project ``project``."""

    def __init__(self, project: str) -> None:
        self.project = project
        self.network = f"{project}_{NETWORK}"

    def compose(self, *args: str, timeout_s: float = 240.0) -> subprocess.CompletedProcess:
        return run("podman-compose", "-p", self.project, "-f", str(COMPOSE_FILE), *args, timeout_s=timeout_s)

    def up(self) -> None:
        self.compose("up", "-d")

    def down(self) -> None:
        """Stop and remove the containers, the volume and the network (podman-compose 1.0
        leaves the network behind)."""
        self.compose("down", "-v")
        run("podman", "network", "rm", "-f", self.network, check=False)

    def container(self, service: str) -> str:
        return f"{self.project}_{service}_1"

    def address(self, service: str) -> str:
        """The container's address on the stack's network (it changes when it restarts)."""
        out = run("podman", "inspect", self.container(service)).stdout
        return json.loads(out)[0]["NetworkSettings"]["Networks"][self.network]["IPAddress"]

    def running(self) -> set[str]:
        out = run("podman", "ps", "--filter", f"label=io.podman.compose.project={self.project}",
                  "--format", "{{.Names}}").stdout
        return {name.removeprefix(f"{self.project}_").removesuffix("_1") for name in out.split()}

    def kill(self, service: str) -> None:
        run("podman", "kill", self.container(service))

    def start(self, service: str) -> None:
        run("podman", "start", self.container(service))

    def restart(self, service: str) -> None:
        run("podman", "restart", self.container(service))

    def logs(self, service: str) -> str:
        done = run("podman", "logs", self.container(service), check=False)
        return done.stdout + done.stderr

    def python_in(self, network: str, code: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
        """Run ``python3 -c code`` in a throw-away container of the image on ``network``."""
        return run("podman", "run", "--rm", "--network", network, "--entrypoint", "python3", IMAGE, "-c", code,
                   timeout_s=timeout_s, check=False)
