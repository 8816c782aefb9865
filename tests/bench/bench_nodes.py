"""Benchmark: lean nodes. Every service of the SITL stack with a camera (router, sim with
its camera, bridge over UDP, camera ingest, contract VO, fusion, MPC) started one after the
other as `contractflight` processes over Zenoh, as the launcher starts them: start-up =
spawn -> the service's liveliness token seen; RSS = VmRSS of the running process after
the stack has run SETTLE_S seconds, with its shared-memory part, Pss and USS (private
pages: what this process alone costs; RSS also counts every shared library page it
touched). Reference, measured in the same run: a bare `python -c 'import zenoh'` process
(RSS) and a process that imports zenoh, opens a session to the same router and declares a
token (start-up to liveliness); and what importing the heavy libraries alone costs.

Run: .venv/bin/python -m tests.bench.bench_nodes
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from schemas.stack import ServiceSpec, load_stack
from services.runtime.launcher import service_argv
from services.runtime.selfcheck import free_port
from tests.bench.machine import describe

SETTLE_S = 6.0
START_TIMEOUT_S = 30.0
TARGET_RSS_MB, TARGET_START_S = 80.0, 1.5
VEHICLE = "v1"
REF_TOKEN = "zenoh_reference"


def stack_text(port: int, udp: list[int]) -> str:
    """deploy/stacks/sitl.toml with the sim's camera on, the camera ingest and the contract
    VO instead of the injected estimator, on free ports (the machine is shared): udp =
    the offboard and GCS ports and the sim's two local ones."""
    root = Path("deploy/stacks").resolve()
    return f"""vehicle = "{VEHICLE}"
clock = "wall"
health_period_s = 1.0
[zenoh]
mode = "peer"
connect = ["tcp/127.0.0.1:{port}"]
multicast_scouting = false
shm = true
[[services]]
name = "router"
command = "router"
args = ["--listen", "tcp/127.0.0.1:{port}"]
[[services]]
name = "sim"
command = "sim"
args = ["--personality", "px4", "--links", "udp", "--offboard-port", "{udp[0]}",
        "--gcs-port", "{udp[1]}", "--udp-local-ports", "{udp[2]}", "{udp[3]}"]
[[services]]
name = "bridge"
command = "bridge"
config = "{root / '../bridge.toml'}"
args = ["--url", "udpin:127.0.0.1:{udp[0]}"]
[[services]]
name = "camera"
command = "camera"
config = "{root / '../camera/camera.toml'}"
[[services]]
name = "vo"
command = "vo"
config = "{root / '../vo/vo.toml'}"
[[services]]
name = "fusion"
command = "fusion"
config = "{root / '../fusion.toml'}"
[[services]]
name = "mpc"
command = "mpc"
config = "{root / '../mpc.toml'}"
args = ["run"]
"""


HEAVY = ("scipy", "cv2", "matplotlib", "filterpy", "osqp", "PIL", "cvxpy")


#: processes that import only these, for what each library costs alone (numpy, then the
#: one library each service adds to it)
IMPORTS = ("zenoh", "zenoh, numpy", "zenoh, numpy, cv2", "zenoh, numpy, pymavlink.mavutil",
           "zenoh, numpy, scipy.special", "zenoh, numpy, scipy.stats")


def memory(pid: int) -> dict[str, float]:
    """VmRSS, its shared-memory part (RssShmem: Zenoh's SHM pool pages the process
    touched), Pss (proportional set size) and USS (Private_Clean + Private_Dirty) [MB];
    heavy: which HEAVY libraries are mapped."""
    out: dict[str, float] = {"USS": 0.0}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, val = line.partition(":")
        if key in ("VmRSS", "RssShmem"):
            out[key] = int(val.split()[0]) / 1024.0
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        key, _, val = line.partition(":")
        if key == "Pss":
            out["Pss"] = int(val.split()[0]) / 1024.0
        elif key in ("Private_Clean", "Private_Dirty"):
            out["USS"] += int(val.split()[0]) / 1024.0
    maps = Path(f"/proc/{pid}/maps").read_text()
    out["heavy"] = " ".join(h for h in HEAVY if f"/{h}" in maps)   # type: ignore[assignment]
    return out


class Alive:
    """The set of services whose token is seen, with the time each first appeared."""

    def __init__(self, session: zenoh.Session) -> None:
        self.seen: dict[str, float] = {}
        self._cv = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(f"cf/{VEHICLE}/alive/*",
                                                            self._on, history=True)

    def _on(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with self._cv:
                self.seen.setdefault(str(sample.key_expr).rsplit("/", 1)[-1], time.monotonic())
                self._cv.notify_all()

    def wait(self, name: str, timeout_s: float) -> float | None:
        with self._cv:
            self._cv.wait_for(lambda: name in self.seen, timeout_s)
            return self.seen.get(name)


def reference_child(port: int) -> list[str]:
    code = ("import zenoh, json, time; c = zenoh.Config(); "
            "c.insert_json5('scouting/multicast/enabled', 'false'); "
            f"c.insert_json5('connect/endpoints', json.dumps(['tcp/127.0.0.1:{port}'])); "
            f"s = zenoh.open(c); t = s.liveliness().declare_token('cf/{VEHICLE}/alive/{REF_TOKEN}'); "
            "time.sleep(3600)")
    return [sys.executable, "-c", code]


def main() -> None:
    port = free_port()
    procs: list[tuple[str, subprocess.Popen]] = []
    rows: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="cf-bench-nodes-") as tmp:
        path = Path(tmp) / "stack.toml"
        path.write_text(stack_text(port, [free_port() for _ in range(4)]))
        stack = load_stack(path)
        try:
            bare = subprocess.Popen([sys.executable, "-c", "import zenoh, time; time.sleep(3600)"])
            procs.append(("bare", bare))
            router = subprocess.Popen(service_argv(stack.services[0], path),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            procs.append(("router", router))
            time.sleep(1.5)
            conf = zenoh.Config()
            conf.insert_json5("scouting/multicast/enabled", "false")
            conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
            with zenoh.open(conf) as session:
                alive = Alive(session)
                rows[REF_TOKEN] = start(alive, REF_TOKEN, reference_child(port), procs)
                for spec in stack.services[1:]:
                    rows[spec.name] = start(alive, spec.name, service_argv(spec, path), procs)
                time.sleep(SETTLE_S)
                for name, p in procs:
                    rows.setdefault(name, {}).update(memory(p.pid) if p.poll() is None else {})
                    rows[name]["exited"] = float(p.poll() is not None)
        finally:
            for _, p in reversed(procs):
                p.terminate()
            for _, p in procs:
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
    print(report(rows, stack.services))
    print(import_report(import_costs()))


def cpu_s(pid: int) -> float:
    """User + system CPU time the process has used so far [s] (/proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def start(alive: Alive, name: str, argv: list[str], procs: list) -> dict[str, float]:
    """Spawn argv; seconds until the token of `name` is seen (nan on timeout), and the CPU
    seconds the process had used by then (independent of how loaded the machine is)."""
    t0 = time.monotonic()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    procs.append((name, p))
    t = alive.wait(name, START_TIMEOUT_S)
    cpu = cpu_s(p.pid) if p.poll() is None else float("nan")
    return {"start_s": float("nan") if t is None else t - t0, "cpu_s": cpu}


def import_costs() -> dict[str, dict[str, float]]:
    """For each IMPORTS line: a fresh process's import time [s] (its own clock) and memory."""
    out = {}
    for modules in IMPORTS:
        code = (f"import time; t = time.perf_counter(); import {modules}; "
                "print(time.perf_counter() - t, flush=True); time.sleep(60)")
        p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        try:
            assert p.stdout is not None
            took = float(p.stdout.readline())
            out[modules] = {"import_s": took, **memory(p.pid)}
        finally:
            p.terminate()
            p.wait(5)
    return out


def report(rows: dict[str, dict], services: list[ServiceSpec]) -> str:
    nan = float("nan")
    bare, ref = rows["bare"].get("VmRSS", nan), rows[REF_TOKEN]
    out = ["## Nodes", "", f"Machine: {describe()}", "",
           "Every service of a SITL stack with a camera (sim with its camera, bridge over UDP, "
           "camera ingest, contract VO, fusion, MPC), started one after the other as "
           "`contractflight` processes over Zenoh (SHM on) through a `contractflight router`. "
           "Start-up: spawn -> its liveliness token seen by this process, and the CPU time "
           "(user + system) the process had used by then, which the machine's load does not "
           f"inflate. Memory after the stack ran {SETTLE_S:.0f} s: VmRSS, of which RssShmem "
           "(Zenoh's shared-memory pool pages it touched, shared between processes); Pss; USS "
           "(its private pages: what this process alone adds; RSS also counts every page of "
           "the shared libraries it touched, which all processes share). References in the "
           f"same run: `python -c 'import zenoh'` (RSS {bare:.0f} MB) and a process that "
           "imports zenoh, opens a session to the router and declares a token (start-up "
           f"{ref.get('start_s', nan):.2f} s, CPU {ref.get('cpu_s', nan):.2f} s, RSS "
           f"{ref.get('VmRSS', nan):.0f} MB).", "",
           "| service | start-up to liveliness (s) | CPU to liveliness (s) | RSS (MB) | of it "
           "shm (MB) | Pss (MB) | USS (MB) | RSS vs bare import zenoh | heavy libraries "
           "mapped | target |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---|---|"]
    for spec in services:
        r = rows.get(spec.name, {})
        s, m = r.get("start_s", nan), r.get("VmRSS", nan)
        ok = (s <= TARGET_START_S or spec.command == "router") and m <= TARGET_RSS_MB
        exited = " (exited)" if r.get("exited") else ""
        out.append(f"| {spec.name}{exited} | {s:.2f} | {r.get('cpu_s', nan):.2f} | {m:.0f} | "
                   f"{r.get('RssShmem', nan):.0f} | {r.get('Pss', nan):.0f} | "
                   f"{r.get('USS', nan):.0f} | {m / bare:.1f}x | {r.get('heavy', '')} | start "
                   f"<= {TARGET_START_S} s, RSS <= {TARGET_RSS_MB:.0f} MB "
                   f"{'ok' if ok else 'MISSED'} |")
    return "\n".join(out)


def import_report(costs: dict[str, dict[str, float]]) -> str:
    """What importing a library costs a fresh process, against `import zenoh` alone."""
    nan = float("nan")
    base = costs.get("zenoh", {})
    out = ["", "What the heavy libraries cost alone, in the same run (a fresh `python -c "
           "'import ...'` each; import time on its own clock):", "",
           "| imports | import (s) | RSS (MB) | USS (MB) | RSS over import zenoh (MB) |",
           "|---|---:|---:|---:|---:|"]
    for modules, c in costs.items():
        out.append(f"| {modules} | {c.get('import_s', nan):.2f} | {c.get('VmRSS', nan):.0f} | "
                   f"{c.get('USS', nan):.0f} | "
                   f"{c.get('VmRSS', nan) - base.get('VmRSS', nan):+.0f} |")
    return "\n".join(out)


if __name__ == "__main__":
    main()
