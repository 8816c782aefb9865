"""The .tlog of the bridge's link (issue 15, bridge/tlog.py): the real sim and the bridge
in lockstep over the in-process pipe (real MAVLink 2 bytes), the file then read by
pymavlink's own mavlogdump.py as a user would; a file is never overwritten."""
from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

import msgspec

from bridge.tlog import TIME_FIELD, TlogWriter, exclusive_file
from tests.bridge.lockstep_harness import lockstep_config, lockstep_sim_bridge


def _mavlogdump(path: Path) -> Counter[str]:
    exe = Path(sys.executable).parent / "mavlogdump.py"
    out = subprocess.run([sys.executable, str(exe), "--types", "HEARTBEAT,HIGHRES_IMU,SET_ATTITUDE_TARGET,"
                          "COMMAND_LONG,COMMAND_ACK,PARAM_VALUE", str(path)],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    return Counter(m.group(1) for m in re.finditer(r"^\S+ \S+: (\w+) \{", out, re.M))


def test_the_tlog_of_a_lockstep_flight_opens_in_mavlogdump_with_both_directions(tmp_path):
    cfg = lockstep_config()
    pattern = str(tmp_path / "flight-{time}.tlog")
    cfg = msgspec.structs.replace(cfg, link=msgspec.structs.replace(cfg.link, tlog_path=pattern))
    with lockstep_sim_bridge("px4", cfg) as (stack, _sim, bridge):
        stack.run_for(2.0)
        path, frames = bridge.link.tlog.path, bridge.link.tlog.frames
    assert re.fullmatch(r"flight-\d{8}T\d{6}Z\.tlog", path.name)
    seen = _mavlogdump(path)
    assert seen["HIGHRES_IMU"] >= 400 - 2 and seen["PARAM_VALUE"] >= 1     # from the autopilot, 200 Hz
    assert seen["HEARTBEAT"] >= 2 + 2 and seen["COMMAND_LONG"] >= 4       # ours and its; rate requests
    assert seen["COMMAND_ACK"] == seen["COMMAND_LONG"]
    data = path.read_bytes()
    n, pos = 0, 0
    while pos < len(data):                                               # record by record
        assert data[pos + 8] == 0xFD                                     # a MAVLink 2 frame follows the time
        length = data[pos + 9]
        signed = data[pos + 10] & 1
        pos += 8 + 12 + length + (13 if signed else 0)
        n += 1
    assert pos == len(data) and n == frames


def test_a_tlog_never_overwrites_a_file(tmp_path):
    target = tmp_path / "link.tlog"
    target.write_bytes(b"an earlier flight")
    a = TlogWriter(str(target), unix_us=lambda: 1_700_000_000_000_000)
    b = TlogWriter(str(target))
    a.write(b"\xfd\x00")
    a.close()
    b.close()
    assert target.read_bytes() == b"an earlier flight"
    assert a.path.name == "link-1.tlog" and b.path.name == "link-2.tlog"
    assert a.path.read_bytes() == TIME_FIELD.pack(1_700_000_000_000_000) + b"\xfd\x00"
    path, f = exclusive_file(str(tmp_path / "x-{time}.tlog"), now_s=0.0)
    f.close()
    assert path.name == "x-19700101T000000Z.tlog"
