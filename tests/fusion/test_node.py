"""The fusion node as a real process on a real Zenoh session: sensor messages in,
frame and current StateEstimates out, flags in its Health."""
import time

import msgspec

from schemas import AttitudeSample, Health, ImuSample, RangeSample, StateEstimate, VoEstimate
from schemas.stack import ZenohConfig
from schemas.topics import topic_for
from services.runtime.bus import Bus
from services.runtime.liveliness import LivelinessWatcher
from services.runtime.session import open_session
from tests.fusion.kinematic import SIGMA_M, SIGMA_V, sensor_stream
from tests.procs import free_endpoint, spawn, stop

VEHICLE = "fusiontest"


def _shift(msg, t0: int):
    return msgspec.structs.replace(msg, stamp_ns=msg.stamp_ns + t0)


def test_node_fuses_bus_messages_and_publishes_frame_and_current_estimates():
    imu, vo = sensor_stream(3.0, SIGMA_M, SIGMA_V, seed=5)
    ep = free_endpoint()
    frames: list[StateEstimate] = []
    current: list[StateEstimate] = []
    health: list[Health] = []
    with open_session(ZenohConfig(listen=[ep])) as session:
        bus = Bus(session, VEHICLE)
        watcher = LivelinessWatcher(session, VEHICLE)
        bus.subscribe(StateEstimate, frames.append)
        bus.subscribe(topic_for("state/current"), current.append)
        bus.subscribe("health/{service}", health.append, "fusion")
        pubs = {t: bus.publisher(t) for t in (AttitudeSample, ImuSample, RangeSample, VoEstimate)}
        proc = spawn("fusion", "--connect", ep, "--vehicle", VEHICLE, "--config", "deploy/fusion.toml")
        try:
            assert watcher.wait_for("fusion", True, 20)
            time.sleep(0.5)
            t0 = time.monotonic_ns() - imu[0][0]
            start, j = time.monotonic(), 0
            for t_ns, att, sample, rng_msg in imu:
                while time.monotonic() - start < t_ns * 1e-9 - 0.004:
                    time.sleep(0.001)
                pubs[AttitudeSample].put(_shift(att, t0))
                pubs[ImuSample].put(_shift(sample, t0))
                if rng_msg is not None:
                    pubs[RangeSample].put(_shift(rng_msg, t0))
                while j < len(vo) and vo[j].stamp_ns + 30_000_000 <= t_ns:
                    pubs[VoEstimate].put(_shift(vo[j], t0))
                    j += 1
            deadline = time.monotonic() + 3
            while time.monotonic() < deadline and not health:
                time.sleep(0.1)
        finally:
            rc, _ = stop(proc)
    assert rc == 0
    assert len(frames) > 0.8 * j
    assert {f.kind for f in frames} == {"frame"} and {c.kind for c in current} == {"current"}
    assert len(current) > 50
    assert isinstance(health[-1], Health) and health[-1].service == "fusion"
