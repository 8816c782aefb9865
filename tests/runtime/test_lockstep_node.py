"""A Node in lockstep: the whole Node API (subscribe FIFO / latest, every, at,
input_queue, watch_liveliness, commands, Health) served by the executor at exact stack
times, asserted exactly (no wall clock anywhere)."""
from __future__ import annotations

import pytest

from schemas.messages import Command, CommandReply, Health, ImuSample, RangeSample
from schemas.stack import StackConfig
from services.runtime.lockstep import LockstepStack
from services.runtime.node import DEFERRED, Node

MS = 1_000_000


class Probe(Node):
    """Records what it is served, with the stack time, in the order it is served."""

    service = "probe"

    def setup(self) -> None:
        self.seen: list[tuple] = []
        self.raw_drops = 0
        self.pub = self.publisher(RangeSample)
        self.subscribe(ImuSample, self.on_imu, maxlen=8)
        self.subscribe(RangeSample, self.on_range, latest=True)
        self.push_raw = self.input_queue(self.on_raw, maxlen=2, on_drop=self.count_raw_drop)
        self.watcher = self.watch_liveliness(self.on_live)
        self.every(0.010, self.tick)

    def on_imu(self, m: ImuSample) -> None:
        self.seen.append(("imu", self.clock.now_ns(), m.stamp_ns))

    def on_range(self, m: RangeSample) -> None:
        self.seen.append(("range", self.clock.now_ns(), m.distance_m))

    def on_raw(self, item) -> None:
        self.seen.append(("raw", self.clock.now_ns(), item))

    def count_raw_drop(self) -> None:
        self.raw_drops += 1

    def on_live(self, service: str, alive: bool) -> None:
        self.seen.append(("live", self.clock.now_ns(), service, alive))

    def tick(self, now_ns: int) -> None:
        self.seen.append(("tick", now_ns))
        self.pub.put(RangeSample(stamp_ns=now_ns, distance_m=now_ns / 1e9))

    def on_command(self, cmd: Command):
        if cmd.verb == "later":   # answered 5 ms of stack time later
            self.at(self.clock.now_ns() + 5 * MS, lambda now: self.reply(cmd, True, f"done at {now}"))
            return DEFERRED
        if cmd.verb == "boom":
            raise RuntimeError("boom")
        return None


def _ask(stack: LockstepStack, service: str, verb: str, timeout_s: float = 5.0) -> CommandReply:
    reply = stack.command(service, verb, timeout_s=timeout_s)
    assert reply is not None, f"{service} did not answer {verb!r}"
    return reply


def _stack() -> tuple[LockstepStack, Probe]:
    stack = LockstepStack(StackConfig(vehicle="lt", health_period_s=0.5))
    probe = Probe(stack.stack, None, clock=stack.clock)
    stack.add("probe", probe)
    stack.start()
    return stack, probe


def _imu(t: int) -> ImuSample:
    return ImuSample(stamp_ns=t, accel_mps2=(0.0, 0.0, -9.81), gyro_radps=(0.0, 0.0, 0.0))


def test_inputs_timers_and_liveliness_are_served_in_the_executors_order():
    stack, probe = _stack()
    imu = stack.bus.publisher(ImuSample)
    other = stack.bus.declare_alive("other")
    imu.put(_imu(1))
    probe.push_raw("a")
    imu.put(_imu(2))
    stack.run_until(10 * MS)
    other.undeclare()
    stack.run_until(20 * MS)
    assert probe.lockstep and probe.seen == [
        ("live", 0, "probe", True),   # its own token: alive once setup is done
        ("live", 0, "other", True), ("imu", 0, 1), ("raw", 0, "a"), ("imu", 0, 2),
        ("tick", 10 * MS), ("range", 10 * MS, 0.01),
        ("live", 10 * MS, "other", False),
        ("tick", 20 * MS), ("range", 20 * MS, 0.02),
    ]
    stack.close()


def test_latest_keeps_the_newest_and_a_full_input_queue_drops_the_oldest():
    stack, probe = _stack()
    rng = stack.bus.publisher(RangeSample)
    for d in (1.0, 2.0, 3.0):
        rng.put(RangeSample(distance_m=d))
    for item in "xyz":
        probe.push_raw(item)
    stack.run_until(0)
    served = [e for e in probe.seen if e[0] in ("range", "raw")]
    assert served == [("range", 0, 3.0), ("raw", 0, "y"), ("raw", 0, "z")]
    assert probe.raw_drops == 1
    assert probe.subscribe is not None and stack.nodes["probe"].stats.drops == 2  # two ranges replaced
    stack.close()


def test_commands_are_answered_in_stack_time_deferred_ones_exactly_when_replied():
    stack, probe = _stack()
    stack.run_until(3 * MS)
    assert _ask(stack, "probe", "ping").message == "pong"
    unknown = _ask(stack, "probe", "fly")
    assert not unknown.ok and "unknown verb" in unknown.message
    later = _ask(stack, "probe", "later")
    assert later.ok and later.message == f"done at {8 * MS}" and later.stamp_ns == 8 * MS
    assert stack.now_ns() == 8 * MS   # the command ran the stack only until its reply
    failed = stack.command("nobody", "ping", timeout_s=0.1)
    assert failed is None and stack.now_ns() == 108 * MS
    stack.close()


def test_a_failing_callback_is_counted_and_reported_and_the_node_goes_on():
    stack, probe = _stack()
    assert stack.command("probe", "boom", timeout_s=0.05) is None
    stack.run_until(60 * MS)
    assert stack.callback_errors() == {"probe": 1}
    assert "boom" in probe.health.last_error
    assert probe.seen[-2] == ("tick", 60 * MS)
    stack.close()


def test_a_retried_command_is_acted_on_once_and_answered_again():
    stack, probe = _stack()
    replies: list = []
    stack.tap("cmd/{service}/reply", replies.append, service="probe")
    pub = stack.bus.publisher("cmd/{service}", "probe")
    for _ in range(4):   # at 0, 2, 4 ms (pending: no answer) and 6 ms (answered again)
        pub.put(Command(target="probe", verb="later", request_id=77))
        stack.run_for(0.002)
    stack.run_for(0.01)
    assert [r.message for r in replies] == [f"done at {5 * MS}"] * 2  # retries after the reply
    assert len({r.seq for r in replies}) == 2 and len({r.stamp_ns for r in replies}) == 1
    stack.close()


def test_health_is_an_executor_timer_and_the_same_in_every_run():
    runs = []
    for _ in range(2):
        stack, _probe = _stack()
        health: list[Health] = []
        stack.tap("health/{service}", health.append, service="probe")
        stack.run_for(1.2)
        stack.close()
        runs.append(health)
    assert [h.stamp_ns for h in runs[0]] == [500 * MS, 1000 * MS]
    assert runs[0] == runs[1]
    h = runs[0][-1]
    assert h.state == "running" and h.uptime_s == 1.0 and "worker_stalled" not in h.flags
    assert h.pid == 0 and h.cpu_s == 0.0   # the one process is not any node's
    out = {t.key: t for t in h.topics if t.direction == "out"}
    assert out["cf/lt/fcu/range"].count == 100 and out["cf/lt/fcu/range"].rate_hz == 100.0


def test_shutdown_stops_the_node_and_its_token_goes_at_once():
    stack, probe = _stack()
    seen: list = []
    stack.bus.watch_liveliness(lambda s, a: seen.append((s, a)))
    stack.run_until(10 * MS)
    assert _ask(stack, "probe", "shutdown").message == "shutting down"
    assert seen == [("probe", True), ("probe", False)]
    ticks = sum(e[0] == "tick" for e in probe.seen)
    stack.run_until(100 * MS)
    assert sum(e[0] == "tick" for e in probe.seen) == ticks
    stack.close()


def test_add_refuses_a_node_on_another_clock():
    stack = LockstepStack(StackConfig())
    with pytest.raises(ValueError, match="clock"):
        stack.add("probe", Probe(stack.stack, None))


def test_a_metered_stack_times_each_nodes_callbacks(monkeypatch):
    """The diagnostic clock is injected: every perf_counter reading is 1 s later, so each
    callback costs exactly 1 s; an unmetered stack wraps nothing."""
    import itertools

    import services.runtime.lockstep_driver as driver

    ticks = itertools.count()
    monkeypatch.setattr(driver.time, "perf_counter", lambda: float(next(ticks)))
    stack = LockstepStack(StackConfig(vehicle="lt", health_period_s=0.5), metered=True)
    probe = Probe(stack.stack, None, clock=stack.clock)
    stack.add("probe", probe)
    stack.start()
    stack.run_until(30 * MS)
    # liveliness (own token), ticks at 10/20/30 ms, each tick's range sample
    assert stack.cost_s() == {"probe": float(len(probe.seen))} and len(probe.seen) == 7
    detail = stack.cost_s(by_callback=True)
    assert detail["probe.tick"] == 3.0 and detail["probe.on_range"] == 3.0 and detail["probe.on_imu"] == 0.0
    stack.close()
    plain, _ = _stack()
    assert plain.cost_s() == {"probe": 0.0} and plain.executor.metered is False
    plain.close()
