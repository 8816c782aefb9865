"""`contractflight report FILE.mcap` on the recorded 30 s SITL flight: the flight's figures
(reference/position, mode, tracking cost; setpoint timing) as PNG files and a --json
summary read from the recording alone (the MPC config recorded with it gives the
reference); exit codes 1 (no flight in the file) and 2 (not a recording)."""
from __future__ import annotations

import msgspec

from schemas.messages import GroundTruth
from services.recorder.flight_report import FlightSummary
from services.recorder.mcap_reader import read_recording
from services.recorder.mcap_writer import RecordingWriter, create_file
from services.recorder.report_cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def test_report_draws_the_flight_and_prints_its_summary_as_json(recorded_flight, tmp_path, capsys):
    assert main([str(recorded_flight.path), "--out", str(tmp_path), "--json"]) == 0
    s = msgspec.json.decode(capsys.readouterr().out, type=FlightSummary)
    setpoints = list(read_recording(recorded_flight.path, ["cf/v1/control/setpoint"]))
    assert s.setpoints is not None and s.setpoints.count == len(setpoints)
    assert s.setpoints.late_at_recorder == 0 and s.setpoints.late_at_bridge == 0
    assert s.setpoints.interval_ms[1] > 0 and s.setpoints.lead_ms[0] > 0
    assert s.scored_frames > 400 and s.rms_pos_m is not None and s.rms_pos_m < 0.1
    assert sum(s.mode_fraction.values()) == 1.0
    assert not s.truncated and s.channels["cf/v1/control/setpoint"] == len(setpoints)
    assert len(s.figures) == 2
    for f in s.figures:
        assert open(f, "rb").read(8) == PNG


def test_report_exit_codes(tmp_path, capsys):
    assert main([str(tmp_path / "missing.mcap")]) == 2
    (tmp_path / "not.mcap").write_bytes(b"not an mcap file at all")
    assert main([str(tmp_path / "not.mcap")]) == 2
    path = tmp_path / "truth-only.mcap"
    with RecordingWriter(create_file(path), path) as w:
        w.write("cf/v1/sim/truth", GroundTruth(stamp_ns=5, position_ned_m=(0, 0, 0), velocity_ned_mps=(0, 0, 0),
                                               q_wxyz=(1, 0, 0, 0)), 5)
    assert main([str(path), "--json", "--no-figures"]) == 1
    s = msgspec.json.decode(capsys.readouterr().out.splitlines()[-1], type=FlightSummary)
    assert s.messages == 4 and s.setpoints is None and s.notes
