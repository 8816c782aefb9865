"""The px4 personality against stock clients from PyPI, used as a new user would (issue 11,
point 9): MAVSDK 4 (the native binding: libcmavsdk ships in the wheel, so it runs offline)
sees the vehicle armable, sets the take-off height, arms, takes off, flies offboard attitude
and lands; MAVProxy (a ground station on the GCS port, driven
through its stdin) arms, disarms, lists modes and fetches parameters. pymavlink is covered
by test_mavlink_endpoint.py. A client that is not installed skips its test with the reason."""
from __future__ import annotations

import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path

import pytest

from tests.procs import running
from tests.sim.mavlink_harness import free_udp_port


@pytest.fixture
def px4_sim_ports():
    """A px4-personality sim (MAVLink only); yields (gcs port, offboard port) it sends to."""
    gcs, offboard = free_udp_port(), free_udp_port()
    with running("sim", "--personality", "px4", "--no-bus", "--no-camera", "--gcs-port", str(gcs),
                 "--offboard-port", str(offboard), "--udp-local-ports", "0", "0") as proc:
        yield gcs, offboard
        assert proc.poll() is None, "the sim died under a stock client"


def wait_for(what: str, fn, timeout_s: float = 20.0, period_s: float = 0.1):
    """fn() until it returns something truthy; fails naming ``what`` after timeout_s."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = fn()
        if got:
            return got
        time.sleep(period_s)
    pytest.fail(f"timed out waiting for {what}")


@pytest.mark.slow  # a take-off, offboard flight and landing in real time
def test_mavsdk_arms_takes_off_flies_offboard_attitude_and_lands(px4_sim_ports) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK not installed (pip install mavsdk)")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Attitude, Offboard
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    _, offboard_port = px4_sim_ports
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{offboard_port}") == mavsdk.ConnectionResult.SUCCESS
    system = sdk.first_autopilot(15.0)
    assert system is not None, "MAVSDK found no autopilot"
    action, offboard, tel, param = Action(system), Offboard(system), Telemetry(system), Param(system)
    assert param.get_param_float("MPC_THR_HOVER") == pytest.approx(0.49, abs=0.01)
    wait_for("armable", lambda: tel.health().is_armable)      # SYS_STATUS pre-arm bit
    action.set_takeoff_altitude(2.0)                          # MIS_TAKEOFF_ALT
    assert action.get_takeoff_altitude() == pytest.approx(2.0)
    action.arm()                                    # NaN in unused params, as MAVSDK sends them
    wait_for("armed", tel.armed)
    action.takeoff()                                # NAV_TAKEOFF: AUTO.TAKEOFF, then HOLD (AUTO.LOITER)
    wait_for("the take-off height", lambda: tel.position_velocity_ned().position.down_m < -1.9)
    wait_for("HOLD after take-off", lambda: tel.flight_mode() == FlightMode.HOLD)
    offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.6))   # above hover: climbs
    offboard.start()
    assert offboard.is_active()
    wait_for("a 0.5 m climb", lambda: tel.position_velocity_ned().position.down_m < -2.5)
    action.land()
    wait_for("landed and disarmed", lambda: not tel.armed(), timeout_s=30.0)
    assert tel.position_velocity_ned().position.down_m > -0.1


def _reader(proc: subprocess.Popen, lines: queue.Queue) -> None:
    assert proc.stdout is not None                   # started with stdout=PIPE
    for line in proc.stdout:
        lines.put(line.rstrip())


def expect(lines: queue.Queue, text: str, seen: list[str], timeout_s: float = 20.0) -> None:
    """Wait for a line of MAVProxy's output containing text."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            line = lines.get(timeout=0.2)
        except queue.Empty:
            continue
        seen.append(line)
        if text in line:
            return
    pytest.fail(f"MAVProxy never printed {text!r}; its output: {seen[-30:]}")


def test_mavproxy_arms_disarms_and_fetches_parameters(px4_sim_ports, tmp_path: Path) -> None:
    exe = shutil.which("mavproxy.py") or str(Path(__import__("sys").executable).parent / "mavproxy.py")
    if not Path(exe).is_file():
        pytest.skip("MAVProxy not installed (pip install MAVProxy)")
    gcs_port, _ = px4_sim_ports
    proc = subprocess.Popen([exe, f"--master=udpin:127.0.0.1:{gcs_port}", f"--state-basedir={tmp_path}",
                             "--default-modules=arm,mode,param,cmdlong,misc,signing"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=tmp_path)
    stdin = proc.stdin
    assert stdin is not None                         # started with stdin=PIPE
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_reader, args=(proc, lines), daemon=True).start()
    seen: list[str] = []
    try:
        expect(lines, "online system 1", seen)
        expect(lines, "Received", seen)              # "Received N parameters" (the full list)
        stdin.write("arm throttle\n")
        stdin.flush()
        expect(lines, "COMPONENT_ARM_DISARM: ACCEPTED", seen)
        expect(lines, "ARMED", seen)
        stdin.write("mode\n")
        stdin.flush()
        expect(lines, "OFFBOARD", seen)              # the PX4 mode table MAVProxy knows
        stdin.write("disarm\n")
        stdin.flush()
        expect(lines, "DISARMED", seen)
        stdin.write("exit\n")
        stdin.close()                           # MAVProxy's input thread ends on EOF
        proc.wait(15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not any("Traceback" in line for line in seen), seen
