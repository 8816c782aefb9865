"""One ``[[services]]`` entry of a stack file, resolved the way its process would resolve
it: the Node class of its command (services/runtime/registry.py), its ``args`` parsed by
that node's own argparse parser, its ``config`` (relative to the stack file) loaded into
the node's config type. Every failure is a StackError naming the file, the service, the
field and the value; nothing is started here.

Used by LockstepStack (to build the nodes) and by the launcher (to check a whole stack
before it starts any process).
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any, NoReturn

from schemas.resources import resolve
from schemas.stack import ServiceSpec, StackConfig, StackError, load_toml_struct
from services.runtime.node_cli import build_parser
from services.runtime.registry import is_node_command, node_argv, node_class


class ResolvedService:
    """A service entry ready to build: ``node_cls(stack, config, args, clock)``."""

    def __init__(self, spec: ServiceSpec, node_cls: type, args: argparse.Namespace, config: Any) -> None:
        self.spec, self.node_cls, self.args, self.config = spec, node_cls, args, config


def _where(stack_path: Path | None, spec: ServiceSpec) -> str:
    return f"{stack_path or 'stack'}: service {spec.name!r}"


def parse_service_args(node_cls: type, argv: list[str], where: str) -> argparse.Namespace:
    """``argv`` through the node's own parser; a bad option is a StackError, not an exit."""
    parser = build_parser(node_cls)

    def error(message: str) -> NoReturn:
        raise StackError(f"{where}: args = {argv!r}: {message}")

    parser.error = error  # type: ignore[method-assign]
    return parser.parse_args(argv)


def resolve_service(spec: ServiceSpec, stack_path: Path | None, extra_args: list[str] | None = None,
                    config: Any = None) -> ResolvedService:
    """The node class, parsed args and config of one entry (``config`` overrides the file)."""
    where = _where(stack_path, spec)
    try:
        cls = node_class(spec.command)
    except KeyError as e:
        raise StackError(f"{where}: command = {spec.command!r}: {e.args[0]}") from None
    args = parse_service_args(cls, [*node_argv(spec.command, list(spec.args)), *(extra_args or [])], where)
    args.stack = str(stack_path) if stack_path else None
    if config is None:
        path = args.config or (str(_relative(stack_path, spec.config)) if spec.config else "")
        if path and not Path(path).is_file():
            raise StackError(f"{where}: config = {spec.config or path!r}: no such file {path}")
        config = load_toml_struct(path, cls.config_type) if path else cls.config_type()
    return ResolvedService(spec, cls, args, config)


def _relative(stack_path: Path | None, path: str) -> Path:
    """``path`` relative to the stack file (schemas.resources: else the shipped copy)."""
    return resolve((stack_path.parent if stack_path else Path(".")) / path)


def check_entries(stack: StackConfig, stack_path: Path | None, known_commands: set[str] | None = None,
                  cpus: bool = True) -> None:
    """The entries' own fields (StackError on the first fault): unique names, known commands
    (default: every ``contractflight`` subcommand), CPUs this machine has (``cpus``: not for
    lockstep, where every node shares one thread), the config files of entries that run no
    Node."""
    if known_commands is None:
        from services.runtime.cli import COMMANDS

        known_commands = set(COMMANDS)
    seen: set[str] = set()
    usable = os.sched_getaffinity(0)
    for spec in stack.services:
        where = _where(stack_path, spec)
        if spec.name in seen:
            raise StackError(f"{where}: name = {spec.name!r}: duplicate service name")
        seen.add(spec.name)
        if spec.command not in known_commands:
            raise StackError(f"{where}: command = {spec.command!r}: unknown command; known: "
                             f"{sorted(known_commands)}")
        bad_cpus = sorted(set(spec.cpus) - usable) if cpus else []
        if bad_cpus:
            raise StackError(f"{where}: cpus = {list(spec.cpus)}: CPU {bad_cpus} not available here "
                             f"(usable: {sorted(usable)})")
        if not is_node_command(spec.command) and spec.config and not _relative(stack_path, spec.config).is_file():
            raise StackError(f"{where}: config = {spec.config!r}: no such file "
                             f"{_relative(stack_path, spec.config)}")


def check_stack(stack: StackConfig, stack_path: Path | None, known_commands: set[str] | None = None) -> None:
    """Every entry of a stack, checked before anything starts: ``check_entries``, then each
    enabled node's args and config file, as its process would read them."""
    check_entries(stack, stack_path, known_commands)
    for spec in stack.services:
        if spec.enabled and is_node_command(spec.command):
            resolve_service(spec, stack_path)
