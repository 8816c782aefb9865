"""Firmware in the loop for the tests: ``contractflight sim --backend ...`` with the bus (its
GroundTruth collected over Zenoh) starting real firmware itself, plus a pymavlink link to that
firmware, and the attitude comparison between our physics' truth and the firmware's ATTITUDE.

Used by tests/autopilot/test_fil_*.py; the firmware binaries come from its conftest fixtures.
"""
from __future__ import annotations

import bisect
import math
import re
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import zenoh
from pymavlink import mavutil

from schemas.codec import codec_for
from schemas.frames import from_euler, qconj, qmul, to_euler
from schemas.messages import Command, GroundTruth
from schemas.topics import key_for
from tests.procs import free_endpoint, spawn, stop

mavlink = mavutil.mavlink
VEHICLE = "fil"


@dataclass
class Truth:
    """GroundTruth samples as they arrive (stamps: the stack's monotonic clock) [ns]."""

    stamps: list[int] = field(default_factory=list)
    samples: list[GroundTruth] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, t: GroundTruth) -> None:
        with self.lock:
            self.stamps.append(t.stamp_ns)
            self.samples.append(t)

    def at(self, t_ns: int) -> GroundTruth | None:
        """The latest sample stamped at or before t_ns."""
        with self.lock:
            i = bisect.bisect_right(self.stamps, t_ns) - 1
            return self.samples[i] if i >= 0 else None

    def latest(self) -> GroundTruth | None:
        with self.lock:
            return self.samples[-1] if self.samples else None


@dataclass
class AttitudePair:
    """The firmware's ATTITUDE at its arrival (monotonic ns) and our truth then: angles [deg]."""

    t_ns: int
    tilt_err_deg: float
    yaw_err_deg: float
    truth_z_m: float


def attitude_error_deg(q_truth, roll: float, pitch: float, yaw: float) -> tuple[float, float]:
    """(tilt error, yaw error) [deg] between the truth quaternion and the firmware's Euler angles:
    the rotation q_truth^-1 q_fw split into its roll/pitch part (angle between the body z axes)
    and the yaw difference."""
    q_fw = from_euler(roll, pitch, yaw)
    d = qmul(qconj(tuple(q_truth)), q_fw)
    w, x, y, _ = d
    tilt = 2.0 * math.degrees(math.asin(min(1.0, math.sqrt(x * x + y * y))))
    dyaw = (yaw - to_euler(tuple(q_truth))[2] + math.pi) % (2 * math.pi) - math.pi
    return tilt, abs(math.degrees(dyaw))


@dataclass
class FilRun:
    proc: subprocess.Popen
    truth: Truth
    conn: mavutil.mavfile
    target_system: int
    session: zenoh.Session
    pairs: list[AttitudePair] = field(default_factory=list)

    def sim_command(self, verb: str, value: float = 0.0) -> None:
        """A Command to the sim on cmd/sim (as `contractflight cmd sim VERB` sends it)."""
        pub = self.session.declare_publisher(key_for("cmd/{service}", VEHICLE, "sim"))
        pub.put(codec_for(Command).encode(Command(target="sim", verb=verb, value=value)))
        pub.undeclare()

    def recv(self, types: list[str] | str | None = None, timeout_s: float = 1.0):
        """The next MAVLink message (of types), pairing every ATTITUDE with our truth on the way."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.01, end - time.monotonic()))
            if msg is None:
                return None
            if msg.get_srcSystem() != self.target_system:
                continue
            if msg.get_type() == "ATTITUDE":
                self._pair(msg)
            if types is None or msg.get_type() in ([types] if isinstance(types, str) else types):
                return msg
        return None

    def _pair(self, msg) -> None:
        now = time.monotonic_ns()
        t = self.truth.at(now)
        if t is None or now - t.stamp_ns > 100_000_000:
            return
        tilt, yaw = attitude_error_deg(t.q_wxyz, msg.roll, msg.pitch, msg.yaw)
        self.pairs.append(AttitudePair(now, tilt, yaw, t.position_ned_m[2]))

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0):
        """COMMAND_LONG to the autopilot; its COMMAND_ACK (None if none came)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, cmd, 0, *p)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            ack = self.recv("COMMAND_ACK", end - time.monotonic())
            if ack is not None and ack.command == cmd:
                return ack
        return None

    def message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz, timeout_s=1.0)

    def attitude_target(self, roll: float, pitch: float, yaw: float, thrust: float) -> None:
        """SET_ATTITUDE_TARGET: attitude + thrust, body rates ignored (type_mask 0b111)."""
        self.conn.mav.set_attitude_target_send(0, self.target_system, mavlink.MAV_COMP_ID_AUTOPILOT1, 0b00000111,
                                               list(from_euler(roll, pitch, yaw)), 0.0, 0.0, 0.0, thrust)


def firmware_pid(log_text: str) -> int | None:
    m = re.search(r"firmware pid (\d+)", log_text)
    return int(m.group(1)) if m else None


@contextmanager
def fil_sim(args: list[str], mav_url: str, target_system: int, log_lines: list[str]) -> Iterator[FilRun]:
    """The sim (with the bus, truth collected) and a MAVLink link to its firmware at mav_url.
    Stops the sim (which stops the firmware) on exit; its output lands in log_lines."""
    from schemas.stack import ZenohConfig
    from services.runtime.session import open_session

    endpoint = free_endpoint()
    proc = spawn("sim", "--listen", endpoint, "--vehicle", VEHICLE, "--no-camera", *args)
    out = proc.stdout
    assert out is not None                                     # spawn pipes the sim's output
    reader = threading.Thread(target=lambda: log_lines.extend(line.rstrip() for line in out), daemon=True)
    reader.start()
    truth = Truth()
    conn = None
    try:
        with open_session(ZenohConfig(connect=[endpoint])) as s:
            dec = codec_for(GroundTruth)
            sub = s.declare_subscriber(key_for(GroundTruth, VEHICLE),
                                       lambda smp: truth.add(dec.decode(smp.payload.to_bytes())))
            extra = {"autoreconnect": True} if mav_url.startswith("tcp:") else {}   # a rebooted SITL's SERIAL0
            conn = mavutil.mavlink_connection(mav_url, source_system=245, retries=60,
                                              source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER, **extra)
            try:
                yield FilRun(proc, truth, conn, target_system, s)
            finally:
                sub.undeclare()
    finally:
        if conn is not None:
            conn.close()
        stop(proc, timeout_s=20.0)
        reader.join(timeout=5.0)


def pid_alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def armed(hb) -> bool:
    return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


#: what a companion reads its altitude from: message types -> (z [m, NED], vz [m/s, NED]) updates
LOCAL_POSITION = (("LOCAL_POSITION_NED",), lambda m: (m.z, m.vz))
RANGE_AND_CLIMB = (("DISTANCE_SENSOR", "VFR_HUD"),
                   lambda m: (-m.current_distance / 100.0, None) if m.get_type() == "DISTANCE_SENSOR"
                   else (None, -m.climb))


def hold_altitude(run: FilRun, hover: float, target_d_m: float, seconds: float, source=LOCAL_POSITION) -> list[float]:
    """A companion's altitude PD on the firmware's own estimate (``source``: its
    LOCAL_POSITION_NED, or its range finder reading and climb rate), as SET_ATTITUDE_TARGET
    (level, thrust = hover + 0.12 /m error + 0.10 /(m/s) climb, in [0.2, 0.85]) at 50 Hz;
    our truth z [m] at each step."""
    types, read = source
    z, vz, out = 0.0, 0.0, []
    end = time.monotonic() + seconds
    next_t = time.monotonic()
    while time.monotonic() < end:
        msg = run.recv(list(types), max(0.0, next_t - time.monotonic()))
        if msg is not None:
            new_z, new_vz = read(msg)
            z = z if new_z is None else new_z
            vz = vz if new_vz is None else new_vz
        if time.monotonic() >= next_t:
            next_t += 0.02
            run.attitude_target(0.0, 0.0, 0.0, min(0.85, max(0.2, hover + 0.12 * (z - target_d_m) + 0.10 * vz)))
            t = run.truth.latest()
            if t is not None:
                out.append(t.position_ned_m[2])
    return out


@dataclass
class Flight:
    """What one FIL flight showed: arming time [s], truth z while holding [m], ATTITUDE/truth
    pairs in the air, the truth after landing, and whether the firmware disarmed itself."""

    arm_s: float
    held_z_m: list[float]
    airborne: list[AttitudePair]
    landed: GroundTruth | None
    disarmed: bool

    def summary(self, name: str) -> str:
        tilt = sorted(p.tilt_err_deg for p in self.airborne)
        yaw = sorted(p.yaw_err_deg for p in self.airborne)
        return (f"{name} FIL: armed after {self.arm_s:.1f} s; hold truth z {min(self.held_z_m):.3f}.."
                f"{max(self.held_z_m):.3f} m; ATTITUDE vs truth over {len(tilt)} samples: tilt max {tilt[-1]:.2f} "
                f"p50 {tilt[len(tilt) // 2]:.2f} deg, yaw max {yaw[-1]:.2f} p50 {yaw[len(yaw) // 2]:.2f} deg "
                f"(first {self.airborne[0].yaw_err_deg:.2f}, last {self.airborne[-1].yaw_err_deg:.2f}); landed at z "
                f"{self.landed.position_ned_m[2] if self.landed else float('nan'):.3f} m")


def climb_hold_land(run: FilRun, hover: float, target_d_m: float, land_mode: tuple[float, ...],
                    arm_s: float, source=LOCAL_POSITION) -> Flight:
    """Climb to target_d_m (5 s), hold it (5 s), DO_SET_MODE land_mode, wait (25 s at most)
    for the firmware to disarm after touchdown."""
    hold_altitude(run, hover, target_d_m, 5.0, source)
    n_climb = len(run.pairs)
    held = hold_altitude(run, hover, target_d_m, 5.0, source)
    airborne = [p for p in run.pairs[n_climb:] if p.truth_z_m < -0.5]
    run.command(mavlink.MAV_CMD_DO_SET_MODE, *land_mode)
    end = time.monotonic() + 25.0
    disarmed = False
    while time.monotonic() < end and not disarmed:
        hb = run.recv("HEARTBEAT", 1.0)
        disarmed = hb is not None and not armed(hb)
    return Flight(arm_s, held, airborne, run.truth.latest(), disarmed)


def check_flight(f: Flight, target_d_m: float, log: list[str]) -> None:
    """Disarmed by itself, on the ground; ATTITUDE within 2 deg of the truth, in tilt and in yaw,
    all the time in the air; the second half of the hold within 0.5 m of the target; the firmware stopped."""
    assert f.disarmed, "the firmware did not land and disarm"
    pid = firmware_pid("\n".join(log))
    assert pid is not None and not pid_alive(pid), "the sim left the firmware running"
    assert f.airborne, "no ATTITUDE paired with truth in the air"
    assert max(p.tilt_err_deg for p in f.airborne) < 2.0
    assert max(p.yaw_err_deg for p in f.airborne) < 2.0
    assert all(abs(z - target_d_m) < 0.5 for z in f.held_z_m[len(f.held_z_m) // 2:])
    assert f.landed is not None and f.landed.position_ned_m[2] > -0.05
