"""The real firmware the build scripts install boots here: PX4 SITL with SIH and ArduCopter SITL
(hexa) each start headless on loopback, send their HEARTBEAT with their autopilot type, answer
a PARAM_REQUEST_READ of their hover thrust parameter with the value their defaults set, and
stop on SIGTERM. Binary discovery: conftest.py; build: deploy/sitl/README.md."""
from __future__ import annotations

import fcntl
import os
import re
import signal
import socket
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from pymavlink import mavutil

pytestmark = pytest.mark.autopilot

mavlink = mavutil.mavlink

#: Upper bounds for a boot / an answer on a loaded shared machine; the tests measure nothing.
BOOT_TIMEOUT_S = 120.0
ANSWER_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 20.0
#: Instances tried for each firmware: never 0 (its ports are the ones other tools use).
INSTANCES = range(3, 10)


def port_free(kind: int, port: int) -> bool:
    """Whether 127.0.0.1:port can be bound for `kind` (SOCK_STREAM / SOCK_DGRAM) right now."""
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def px4_lock_free(instance: int) -> bool:
    """No PX4 server holds /tmp/px4_lock-N (PX4's platforms/posix main.cpp: one server per instance)."""
    path = f"/tmp/px4_lock-{instance}"
    if not os.path.exists(path):
        return True
    with open(path, "rb+") as f:
        try:
            fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return False
        fcntl.lockf(f, fcntl.LOCK_UN)
    return True


def px4_ports(instance: int) -> dict[str, int]:
    """The UDP ports PX4 instance N binds or sends to (ROMFS init.d-posix/px4-rc.mavlink)."""
    return {"offboard_remote": 14540 + instance, "offboard_local": 14580 + instance,
            "gcs_local": 18570 + instance, "payload_local": 14280 + instance,
            "gimbal_local": 13030 + instance, "sih_local": 19450 + instance}


def free_px4_instance() -> int:
    for n in INSTANCES:
        if px4_lock_free(n) and all(port_free(socket.SOCK_DGRAM, p) for p in px4_ports(n).values()):
            return n
    pytest.fail(f"no free PX4 instance in {list(INSTANCES)} (lock files or UDP ports taken)")


def free_ardupilot_instance() -> int:
    """-I N moves ArduPilot SITL's ports by 10 N: SERIAL0..2 on TCP 5760/5762/5763, sim I/O on
    UDP 5501-5503, IRLock on UDP 9005 (its console: "Using Irlock at port : 9065" for -I6)."""
    for n in INSTANCES:
        tcp = [5760 + 10 * n + k for k in (0, 2, 3)]
        udp = [5501 + 10 * n + k for k in (0, 1, 2)] + [9005 + 10 * n, 9002 + 10 * n]   # 9002: the JSON physics
        if all(port_free(socket.SOCK_STREAM, p) for p in tcp) and all(port_free(socket.SOCK_DGRAM, p) for p in udp):
            return n
    pytest.fail(f"no free ArduPilot instance in {list(INSTANCES)} (TCP 5760+10N or UDP 5501+10N taken)")


@contextmanager
def firmware(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> Iterator[subprocess.Popen]:
    """Run a firmware binary with its console in cwd/console.log; SIGTERM (then SIGKILL) on exit."""
    with open(cwd / "console.log", "wb") as log:
        proc = subprocess.Popen(argv, cwd=cwd, env=dict(os.environ, **(env or {})), stdin=subprocess.DEVNULL,
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            yield proc
        finally:
            stop(proc)


def stop(proc: subprocess.Popen) -> int | None:
    """SIGTERM and wait; returns the exit code, or None when it had to be killed."""
    if proc.poll() is not None:
        return proc.returncode
    proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return None


def console_tail(cwd: Path, n: int = 30) -> str:
    lines = (cwd / "console.log").read_text(errors="replace").splitlines()
    return "\n".join(lines[-n:])


def wait_autopilot_heartbeat(conn: mavutil.mavfile, proc: subprocess.Popen, timeout_s: float):
    """The first HEARTBEAT of an autopilot component (MAV_COMP_ID_AUTOPILOT1, not a GCS or an
    onboard peer); None if the firmware exits or none arrives in time."""
    for _ in range(int(timeout_s)):
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if msg is not None and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
            return msg
        if proc.poll() is not None:
            return None
    return None


def read_param(conn: mavutil.mavfile, target_system: int, name: str, timeout_s: float):
    """PARAM_REQUEST_READ by name (param_index -1), re-sent each second; the matching PARAM_VALUE or None."""
    for _ in range(int(timeout_s)):
        conn.mav.param_request_read_send(target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, name.encode(), -1)
        msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if msg is not None and msg.param_id == name:
            return msg
    return None


def parm_file_value(files: list[Path], name: str) -> float:
    """The value an ArduPilot --defaults list sets for `name` ("NAME VALUE" or "NAME,VALUE" lines,
    # comments; a later file overrides an earlier one, as ArduPilot loads them)."""
    value = None
    for f in files:
        for line in f.read_text().splitlines():
            fields = re.split(r"[\s,]+", line.split("#", 1)[0].strip())
            if len(fields) >= 2 and fields[0] == name:
                value = float(fields[1])
    assert value is not None, f"{name} is in none of {files}"
    return value


#: PARAM_DEFINE_FLOAT(MPC_THR_HOVER, 0.5f): src/modules/mc_pos_control/multicopter_position_control_params.c
PX4_MPC_THR_HOVER_DEFAULT = 0.5


def px4_airframe_default(etc: Path, airframe: str, name: str) -> float:
    """The `param set-default NAME VALUE` of PX4's airframe script, else PX4's own default."""
    for f in (etc / "init.d-posix" / "airframes").glob(f"*_{airframe}"):
        m = re.search(rf"^\s*param set-default {name}\s+(\S+)", f.read_text(), re.M)
        if m:
            return float(m.group(1))
    return PX4_MPC_THR_HOVER_DEFAULT


def test_px4_sih_boots_and_reports_hover_thrust(px4_sitl_dir: Path, tmp_path: Path) -> None:
    """PX4 SITL, airframe sihsim_quadx, no pxh shell (-d): its offboard link (onboard mode, PX4 port
    14580+N) sends to 14540+N, where we listen (a UDP link locks onto its first peer, so we answer
    from that same port). MAV_SYS_ID is N+1 (init.d-posix/rcS)."""
    n = free_px4_instance()
    ports = px4_ports(n)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports['offboard_remote']}", source_system=245,
                                      source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    run_dir = tmp_path / "px4"
    run_dir.mkdir()
    argv = [str(px4_sitl_dir / "bin" / "px4"), "-d", "-i", str(n), "-w", str(run_dir), str(px4_sitl_dir / "etc")]
    try:
        with firmware(argv, run_dir, env={"PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"}) as proc:
            hb = wait_autopilot_heartbeat(conn, proc, BOOT_TIMEOUT_S)
            assert hb is not None, f"no HEARTBEAT from PX4 (rc {proc.poll()}):\n{console_tail(run_dir)}"
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            assert hb.type == mavlink.MAV_TYPE_QUADROTOR
            assert hb.get_srcSystem() == n + 1

            p = read_param(conn, n + 1, "MPC_THR_HOVER", ANSWER_TIMEOUT_S)
            assert p is not None, f"no PARAM_VALUE MPC_THR_HOVER:\n{console_tail(run_dir)}"
            assert p.param_type == mavlink.MAV_PARAM_TYPE_REAL32
            expected = px4_airframe_default(px4_sitl_dir / "etc", "sihsim_quadx", "MPC_THR_HOVER")
            assert p.param_value == pytest.approx(expected, rel=1e-6)

            rc = stop(proc)
            assert rc == 0, f"PX4 on SIGTERM: rc {rc} (None: killed after {STOP_TIMEOUT_S} s):\n{console_tail(run_dir)}"
    finally:
        conn.close()


def test_arducopter_hexa_boots_and_reports_hover_thrust(ardupilot_sitl_bin: Path,
                                                        ardupilot_defaults_files: list[Path],
                                                        tmp_path: Path) -> None:
    """ArduCopter SITL, --model hexa on -I N (N >= 3), a wiped EEPROM, the default parameter files;
    SERIAL0 (TCP 5760+10N) blocks the boot until a client connects there, which is us."""
    n = free_ardupilot_instance()
    argv = [str(ardupilot_sitl_bin), "--model", "hexa", "--speedup", "1", f"-I{n}", "--wipe",
            "--defaults", ",".join(str(f) for f in ardupilot_defaults_files)]
    with firmware(argv, tmp_path) as proc:
        conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{5760 + 10 * n}", source_system=245,
                                          source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER, retries=30)
        try:
            hb = wait_autopilot_heartbeat(conn, proc, BOOT_TIMEOUT_S)
            assert hb is not None, f"no HEARTBEAT from ArduCopter (rc {proc.poll()}):\n{console_tail(tmp_path)}"
            assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert hb.type == mavlink.MAV_TYPE_HEXAROTOR

            p = read_param(conn, hb.get_srcSystem(), "MOT_THST_HOVER", ANSWER_TIMEOUT_S)
            assert p is not None, f"no PARAM_VALUE MOT_THST_HOVER:\n{console_tail(tmp_path)}"
            expected = parm_file_value(ardupilot_defaults_files, "MOT_THST_HOVER")
            assert p.param_value == pytest.approx(expected, rel=1e-6)

            rc = stop(proc)
            # ArduCopter SITL keeps SIGTERM's default action: it ends by the signal, with no exit code.
            assert rc == -signal.SIGTERM, f"ArduCopter on SIGTERM: rc {rc} (None: killed):\n{console_tail(tmp_path)}"
        finally:
            conn.close()
