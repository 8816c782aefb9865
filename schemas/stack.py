"""The stack file (TOML): which services run on which vehicle with which parameters,
and how their Zenoh sessions connect (DESIGN.md §3-§4). Read by the launcher and by
every node (``--stack FILE``)."""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from schemas.profile import ProfileError
from schemas.toml_io import convert, read_toml

VehicleName = Annotated[str, Meta(pattern=r"^[A-Za-z0-9_\-]{1,32}$")]


class StackError(ProfileError):
    """A stack or service config file that cannot be used (names the field)."""


class ZenohConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """Session settings.

    mode: "peer", "client" or "router". listen / connect: Zenoh endpoints such as
    "tcp/127.0.0.1:7447". multicast_scouting: off by default (DESIGN.md §4: explicit
    endpoints). config_file: a Zenoh JSON5 config applied first (overridden by the
    ZENOH_CONFIG environment variable). shm: enable shared memory transport.
    low_latency: Zenoh's low-latency unicast transport (about 20 % lower round trip
    here) at the price of its QoS priorities; every session of a network must agree.
    tls_dir: directory made by ``contractflight keys`` (relative to the working
    directory): every tls/ endpoint then uses mutual TLS with the CA there and this
    process's own certificate ``<identity>-cert.pem`` (a node: its service name; ``cmd``:
    operator; other tools: gcs), so the router's access control knows who it is. "" =
    no certificates (tls/ endpoints then fail; a SITL stack on loopback uses tcp/).
    """

    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = []
    connect: list[str] = []
    multicast_scouting: bool = False
    config_file: str = ""
    shm: bool = True
    low_latency: bool = False
    tls_dir: str = ""


#: commands the launcher restarts when a stack entry does not say (DESIGN.md §4: without the
#: router no operator command arrives; without the bridge the autopilot flies the last setpoint)
RESTART_BY_DEFAULT = frozenset({"router", "bridge"})


class ServiceSpec(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """One service of the stack.

    name: service name (liveliness token, health topic). command: the
    ``contractflight`` subcommand that runs it. config: path of the service's own
    TOML config (relative to the stack file). args: extra command-line arguments.
    restart: restart it when it dies (the launcher, with back-off from restart_backoff_s
    doubling to 20x that); unset: the router and the bridge restart, the others do not
    (RESTART_BY_DEFAULT). critical: the bridge fails safe
    when its liveliness token goes. cpus: CPU ids the process may run on (empty: any);
    putting the latency-critical chain on one core avoids cross-core wake-ups.
    """

    name: str
    command: str
    config: str = ""
    args: list[str] = []
    enabled: bool = True
    restart: bool | None = None
    restart_backoff_s: Annotated[float, Meta(gt=0.0)] = 0.5
    critical: bool = False
    cpus: list[Annotated[int, Meta(ge=0)]] = []

    def restarts(self) -> bool:
        """Whether the launcher restarts this service when it dies."""
        return self.command in RESTART_BY_DEFAULT if self.restart is None else self.restart


#: the service a ``record = true`` stack runs besides its own (services/recorder/node.py)
RECORDER = ServiceSpec(name="record", command="record", restart=True)


class StackConfig(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A whole stack: one vehicle's services on one Zenoh network.

    clock: "wall" (real time, monotonic), "topic" (stepped by ``cf/<vehicle>/clock``) or
    "lockstep" (every node in one process on an in-process bus, served by a deterministic
    executor on a stepped clock: services/runtime/lockstep.py).
    health_period_s: period of Health messages [s].
    record: record every key of the vehicle with every flight (services/recorder: a node
    of a lockstep stack; ``contractflight up`` starts ``contractflight record`` with it).
    record_dir: directory of those recordings, relative to the working directory; each
    run creates a new ``<vehicle>-<UTC time>-<n>.mcap`` there (docs/recording.md).
    """

    vehicle: VehicleName = "v1"
    clock: Literal["wall", "topic", "lockstep"] = "wall"
    health_period_s: Annotated[float, Meta(gt=0.0)] = 1.0
    zenoh: ZenohConfig = msgspec.field(default_factory=ZenohConfig)
    services: list[ServiceSpec] = []
    record: bool = False
    record_dir: str = "recordings"

    def service(self, name: str) -> ServiceSpec:
        for spec in self.services:
            if spec.name == name:
                return spec
        raise KeyError(f"stack has no service {name!r}; it has {[s.name for s in self.services]}")


def load_toml_struct(path: str | Path, struct: type, error: type[ValueError] = StackError):
    """Load a TOML file into a msgspec Struct; errors name the file, field and value."""
    return convert(read_toml(path, error), struct, str(path), error)


def load_stack(path: str | Path) -> StackConfig:
    """Read and validate a stack file."""
    return load_toml_struct(path, StackConfig)
