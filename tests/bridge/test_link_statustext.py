"""PX4's STATUSTEXTs on fcu/status (issue 17 point 4): PX4 sends texts only on links where
it has seen a ground station, so the bridge also heartbeats as one (MAV_TYPE_GCS, component
190) to a PX4 autopilot, once a second; an ArduPilot autopilot, which sends its texts to
every link, gets none. In lockstep against the scripted peer, exact instants."""
from __future__ import annotations

from bridge.link import GCS_IDENTITY_COMPONENT, mavlink
from tests.bridge.lockstep_harness import lockstep_bridge

MS = 1_000_000


def _gcs_heartbeats(h) -> list[int]:
    return [t for t, m in h.peer.messages("HEARTBEAT")
            if m.type == mavlink.MAV_TYPE_GCS and m.get_srcComponent() == GCS_IDENTITY_COMPONENT]


def test_px4_gets_a_ground_station_heartbeat_every_second_and_its_texts_reach_fcu_status():
    with lockstep_bridge() as h:
        h.run_for(2.0)
        assert _gcs_heartbeats(h) == [1020 * MS, 2020 * MS]    # with our own, once PX4 is known (0.2 s)
        assert all(m.get_srcSystem() == 1 for _, m in h.peer.messages("HEARTBEAT"))
        h.peer.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL,
                                                       b"Arming denied: Resolve system health failures"))
        h.run_for(0.25)
        assert h.last_status().message == "Arming denied: Resolve system health failures"


def test_ardupilot_gets_no_ground_station_heartbeat():
    with lockstep_bridge(autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mode="STABILIZE") as h:
        h.run_for(2.0)
        assert h.node.fcu.personality == "ardupilot" and _gcs_heartbeats(h) == []


def test_a_long_text_in_chunks_is_joined():
    """MAVLink 2 STATUSTEXT id / chunk_seq: PX4 splits texts over 50 characters."""
    long = "Arming denied: Resolve system health failures first"          # 51 characters
    with lockstep_bridge() as h:
        for seq, chunk in enumerate((long[:50], long[50:])):
            h.peer.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_CRITICAL, chunk.encode(), 7, seq))
        h.run_for(0.25)
        assert h.last_status().message == long
        h.peer.send(mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, b"[logger] ./log/x.ulg\t"))
        h.run_for(0.25)
        assert h.last_status().message == "[logger] ./log/x.ulg"
