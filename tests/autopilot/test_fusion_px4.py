"""Fusion tuned for PX4's telemetry (issue 17 item 7): a PX4 flight of the sitl-px4-truth
stack (real PX4 SITL, px4-hil, deploy/autopilots/px4/fusion.toml) re-initialises the filter
0 times and fuses >= 90 % of the valid range readings (the bridge's timing load-tolerant,
stack_harness.LOAD_TOLERANT: the figure is fusion's, not the loop's timing). The counters are fusion's own
(`cmd fusion counts`), read after the landing; the inputs are recorded too
(tests/autopilot/fusion_replay.py: ``CF_FUSION_RECORD=path`` keeps them for profiling)."""
from __future__ import annotations

import json
import os
from pathlib import Path

from tests.autopilot.fusion_replay import InputRecorder, range_acceptance
from tests.autopilot.stack_harness import px4_bridge_edit, stack_run
from tests.autopilot.test_firmware_boots import free_px4_instance

RANGE_ACCEPT_MIN = 0.90


def test_px4_flight_fusion_never_reinitialises_and_fuses_the_range(tmp_path: Path, px4_sitl_dir: Path,
                                                                    capsys) -> None:
    edit = px4_bridge_edit(tmp_path)
    with stack_run("sitl-px4-truth.toml", tmp_path, free_px4_instance(), px4_sitl_dir, edit) as run:
        run.wait_ready()
        rec = InputRecorder(run.obs.bus)
        try:
            run.take_off()
            flight = run.hourglass()
            run.land()
            reply = run.command("counts", service="fusion")
        finally:
            if os.environ.get("CF_FUSION_RECORD"):
                rec.save(Path(os.environ["CF_FUSION_RECORD"]))
    assert reply is not None and reply.ok, reply
    counts = json.loads(reply.message)
    accept = range_acceptance(counts)
    with capsys.disabled():
        print(f"\nPX4 fusion: {counts.get('reinit', 0)} re-initialisations, range fused "
              f"{counts.get('fused_range', 0)} ({accept * 100:.1f} %), hourglass rms {flight.rms_m * 100:.2f} cm; "
              f"counts {counts}; load {os.getloadavg()}")
    assert counts.get("reinit", 0) == 0, counts
    assert accept >= RANGE_ACCEPT_MIN, counts
