"""The in-process bus: a put hands the very Struct to every matching sink at once, in
subscription order, with Zenoh's key expressions and the Bus's counters; liveliness is
synchronous (tokens present first, then every change)."""
from __future__ import annotations

from schemas.messages import ImuSample, RangeSample, StateEstimate
from services.runtime.local_bus import LocalBus, LocalNetwork, key_matches


def _imu(t: int) -> ImuSample:
    return ImuSample(stamp_ns=t, accel_mps2=(0.0, 0.0, -9.81), gyro_radps=(0.0, 0.0, 0.0))


def test_key_expressions_match_like_zenoh():
    assert key_matches("cf/v1/fcu/imu", "cf/v1/fcu/imu")
    assert key_matches("cf/*/fcu/imu", "cf/v2/fcu/imu")
    assert not key_matches("cf/*/imu", "cf/v2/fcu/imu")
    assert key_matches("cf/v1/**", "cf/v1/fcu/imu") and key_matches("cf/**/imu", "cf/v1/fcu/imu")
    assert key_matches("cf/v1/**", "cf/v1")
    assert not key_matches("cf/v1/fcu", "cf/v1/fcu/imu")


def test_put_delivers_the_same_object_synchronously_in_subscription_order():
    net = LocalNetwork()
    a, b = LocalBus(net, "v1"), LocalBus(net, "v1")
    log: list = []
    a.subscribe(ImuSample, lambda m: log.append(("a", m)))
    pub = b.publisher(ImuSample)
    b.subscribe(ImuSample, lambda m: log.append(("b", m)))
    LocalBus(net, "v2").subscribe(ImuSample, lambda m: log.append(("other vehicle", m)))
    msg = _imu(7)
    pub.put(msg)
    assert [who for who, _ in log] == ["a", "b"] and all(m is msg for _, m in log)
    assert msg.seq == 0 and pub.seq == 1 and pub.key == "cf/v1/fcu/imu"
    pub.put(_imu(8))
    assert log[-1][1].seq == 1
    out = {(c.key, c.direction): c.count for c in b.stats.counters}
    assert out[("cf/v1/fcu/imu", "out")] == 2 and out[("cf/v1/fcu/imu", "in")] == 2


def test_a_subscription_made_after_the_publisher_and_wildcards_both_get_messages():
    net = LocalNetwork()
    bus = LocalBus(net, "v1")
    pub = bus.publisher(ImuSample)
    assert not pub.matched
    got: list = []
    bus.subscribe(ImuSample, got.append)
    assert pub.matched
    everything: list = []
    tap = bus.tap_all(lambda key, m: everything.append(key))
    bus.publisher(RangeSample).put(RangeSample(distance_m=1.0))
    pub.put(_imu(1))
    assert len(got) == 1 and everything == ["cf/v1/fcu/range", "cf/v1/fcu/imu"]
    net.detach(tap)
    pub.put(_imu(2))
    assert len(got) == 2 and len(everything) == 2


def test_undeclared_subscription_gets_nothing_and_a_failing_sink_is_counted():
    net = LocalNetwork()
    bus = LocalBus(net, "v1")
    got: list = []
    sub = bus.subscribe(StateEstimate, got.append)
    bad = LocalBus(net, "v1").subscribe(StateEstimate, lambda m: 1 // 0)
    pub = bus.publisher(StateEstimate)
    est = lambda: StateEstimate(position_ned_m=(0.0, 0.0, -1.0), velocity_ned_mps=(0.0, 0.0, 0.0),  # noqa: E731
                                covariance=[0.0] * 36)
    pub.put(est())
    sub.undeclare()
    pub.put(est())
    assert len(got) == 1 and sub.counter.count == 1
    assert bad.counter.drops == 2 and bad.counter.count == 2


def test_liveliness_is_synchronous_with_history():
    net = LocalNetwork()
    mpc, bridge = LocalBus(net, "v1"), LocalBus(net, "v1")
    token = mpc.declare_alive("mpc")
    seen: list = []
    watcher = bridge.watch_liveliness(lambda s, a: seen.append((s, a)))
    assert seen == [("mpc", True)] and watcher.alive() == {"mpc"}
    LocalBus(net, "v2").declare_alive("mpc")  # another vehicle's token: not ours
    fusion = bridge.declare_alive("fusion")
    token.undeclare()
    token.undeclare()  # a second undeclare does nothing
    assert seen == [("mpc", True), ("fusion", True), ("mpc", False)]
    assert watcher.alive() == {"fusion"}
    mpc.close()
    fusion.undeclare()
    watcher.close()
    bridge.declare_alive("camera")
    assert seen[-1] == ("fusion", False)
