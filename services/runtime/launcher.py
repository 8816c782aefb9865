"""`contractflight up --stack FILE`: start a stack's services as processes and supervise them.

Checks the whole stack file first (services/runtime/service_spec.py: unique names, known
commands, CPUs this machine has, each node's args and config file); a fault is an error
naming the file, service, field and value, exit code 2, and nothing is started. Then
starts the services in file order (a ``router`` service first, waiting until its endpoint
accepts connections), watches their liveliness tokens and their processes, restarts the
ones that restart (``restart = true``; unset: the router and the bridge) when they die,
with back-off (``restart_backoff_s``, doubling), and on SIGINT/SIGTERM stops
them in reverse order: SIGTERM, then SIGKILL after ``--grace`` seconds. A service that
cannot be started (or a router that never opens its endpoint) stops the ones already
started, exit code 1. A ``clock = "lockstep"`` stack runs in one process, not here.
"""
from __future__ import annotations

import argparse
import logging
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from schemas.resources import resolve
from schemas.stack import RECORDER, ServiceSpec, StackConfig, StackError, load_stack
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.node_cli import install_signal_handlers
from services.runtime.node_lifecycle import BAD_INPUT
from services.runtime.service_spec import check_stack
from services.runtime.session import SessionConfigError, open_session

log = logging.getLogger(__name__)

#: a restarted service's back-off doubles up to this many times its restart_backoff_s
BACKOFF_GROWTH = 20.0
#: a service that ran this long before it died starts again from its restart_backoff_s [s]
BACKOFF_RESET_AFTER_S = 60.0
#: how long the router may take to open its endpoint [s]
ROUTER_WAIT_S = 30.0


class StartError(RuntimeError):
    """A service of the stack could not be started."""


class Child:
    """One supervised service process."""

    def __init__(self, spec: ServiceSpec, argv: list[str]) -> None:
        self.spec, self.argv = spec, argv
        self.proc: subprocess.Popen | None = None
        self.restarts = 0
        self.backoff_s = spec.restart_backoff_s
        self.next_start = 0.0
        self.started_at = 0.0

    def start(self) -> None:
        log.info("starting %s: %s", self.spec.name, " ".join(self.argv[2:]))
        self.started_at = time.monotonic()
        cpus = set(self.spec.cpus)
        self.proc = subprocess.Popen(self.argv, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                     preexec_fn=(lambda: os.sched_setaffinity(0, cpus)) if cpus else None)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


def service_argv(spec: ServiceSpec, stack_path: Path) -> list[str]:
    """The command line of one service of the stack."""
    argv = [sys.executable, "-m", "services.runtime.cli", spec.command, *spec.args, "--stack", str(stack_path)]
    if spec.command != "router":
        if spec.config:
            argv += ["--config", str((stack_path.parent / spec.config).resolve())]
    return argv


def wait_for_endpoint(endpoint: str, timeout_s: float, alive: Callable[[], bool] = lambda: True) -> bool:
    """True once a tcp/ or tls/HOST:PORT endpoint accepts a (TCP) connection; False after
    ``timeout_s`` or as soon as ``alive()`` (the process that should open it) is False."""
    if not endpoint.startswith(("tcp/", "tls/")):
        return True
    host, _, port = endpoint[4:].rpartition(":")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and alive():
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.1)
    return False


class Launcher:
    def __init__(self, stack: StackConfig, stack_path: Path, grace_s: float = 3.0) -> None:
        self.stack, self.grace_s = stack, grace_s
        self.children = [Child(s, service_argv(s, stack_path)) for s in stack.services if s.enabled]
        if stack.record:   # after the router, before the services: it records from their start
            at = sum(c.spec.command == "router" for c in self.children)
            self.children.insert(at, Child(RECORDER, service_argv(RECORDER, stack_path)))
        self.stop = threading.Event()

    def start_all(self) -> None:
        """Start every child in file order (the router: until its endpoint accepts)."""
        for child in self.children:
            try:
                child.start()
            except (OSError, subprocess.SubprocessError) as e:
                raise StartError(f"cannot start {child.spec.name} ({' '.join(child.argv[2:])}): {e}") from None
            if child.spec.command == "router":
                endpoint = _router_endpoint(child.spec) or (self.stack.zenoh.connect or [""])[0]
                if not wait_for_endpoint(endpoint, ROUTER_WAIT_S, child.alive):
                    if not child.alive() and child.proc is not None:
                        raise StartError(f"router exited with code {child.proc.returncode} before it opened {endpoint}")
                    raise StartError(f"router did not open {endpoint} within {ROUTER_WAIT_S:g} s")

    def run(self) -> int:
        """Start, supervise until stopped, stop. Exit code 0 after a stop, 1 when a start
        or the launcher's own session failed (what was started is stopped)."""
        try:
            self.start_all()
        except StartError as e:
            log.error("%s; stopping what was started", e)
            self.shutdown()
            return 1
        try:
            with open_session(self.stack.zenoh) as session:   # the read-only identity
                watcher = LivelinessWatcher(session, self.stack.vehicle)
                self._supervise()
                watcher.close()
        except SessionConfigError as e:
            log.error("%s; stopping the stack", e)
            return 1
        finally:
            self.shutdown()
        return 0

    def _supervise(self) -> None:
        while not self.stop.wait(0.1):
            now = time.monotonic()
            for child in self.children:
                if child.alive() or child.proc is None:
                    continue
                rc = child.proc.returncode
                if rc == BAD_INPUT and child.next_start == 0.0:   # restarting cannot fix its input
                    log.error("%s exited with code %d (its configuration or command line): not restarted",
                              child.spec.name, rc)
                    child.next_start = float("inf")
                if not child.spec.restarts():
                    if child.next_start == 0.0:
                        log.error("%s exited with code %s (not restarted)", child.spec.name, rc)
                        child.next_start = float("inf")
                    continue
                if child.next_start == 0.0:
                    if now - child.started_at > BACKOFF_RESET_AFTER_S:
                        child.backoff_s = child.spec.restart_backoff_s
                    log.warning("%s exited with code %s; restarting in %.1f s", child.spec.name, rc,
                                child.backoff_s)
                    child.next_start = now + child.backoff_s
                    child.backoff_s = min(child.backoff_s * 2, BACKOFF_GROWTH * child.spec.restart_backoff_s)
                elif now >= child.next_start:
                    child.restarts += 1
                    child.next_start = 0.0
                    child.start()

    def shutdown(self) -> None:
        for child in reversed(self.children):
            if child.alive() and child.proc is not None:
                child.proc.terminate()
        deadline = time.monotonic() + self.grace_s
        for child in reversed(self.children):
            if child.proc is None:
                continue
            try:
                child.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s ignored SIGTERM for %.1f s: killing it", child.spec.name, self.grace_s)
                child.proc.kill()
                child.proc.wait()


def warn_if_unauthenticated(stack: StackConfig, path: str) -> None:
    """One WARNING line for a stack whose bus takes anyone (no TLS directory, no ZENOH_CONFIG)."""
    if not stack.zenoh.tls_dir and not os.environ.get("ZENOH_CONFIG"):
        log.warning("stack %s: the bus is NOT authenticated (no zenoh.tls_dir): any process of this "
                    "host may publish setpoints and commands; for SITL on loopback only, never a vehicle "
                    "(deploy/stacks/companion-*.toml, `contractflight keys`)", path)


def _router_endpoint(spec: ServiceSpec) -> str:
    args = list(spec.args)
    for i, a in enumerate(args[:-1]):
        if a == "--listen":
            return args[i + 1]
    return ""


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="contractflight up", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--stack", required=True, metavar="FILE", help="stack file (deploy/stacks/*.toml)")
    p.add_argument("--grace", type=float, default=3.0, help="seconds between SIGTERM and SIGKILL [s]")
    p.add_argument("--only", action="append", metavar="SERVICE", help="start only these services")
    args = p.parse_args(argv)
    try:
        stack = load_stack(args.stack)
        check_stack(stack, Path(args.stack))
    except StackError as e:
        log.error("%s", e)
        return 2
    if stack.clock == "lockstep":
        log.error("%s: clock = \"lockstep\" runs every node in one process (LockstepStack, e.g. "
                  "`contractflight experiment --stack %s`), not as processes", args.stack, args.stack)
        return 2
    if args.only:
        unknown = set(args.only) - {s.name for s in stack.services}
        if unknown:
            log.error("stack %s has no service %s", args.stack, ", ".join(sorted(unknown)))
            return 2
        stack.services = [s for s in stack.services if s.name in args.only]
    warn_if_unauthenticated(stack, args.stack)
    launcher = Launcher(stack, resolve(args.stack).resolve(), args.grace)
    install_signal_handlers(launcher.stop.set)
    return launcher.run()
