"""Autopilot time -> stack time (core): stack_ns = autopilot_ns + offset(autopilot_ns), with
the offset a straight line over the window, ``offset(r) = a + b (r - r_ref)``: ``b`` is the
skew of the two clocks (PX4 SITL's clock ran at 0.982x wall time: b = +0.018, 18 ms/s),
which a constant offset cannot follow (issue 17).

Both estimators keep, per bin of autopilot time (``window_s / BINS``), the best sample of
that bin, and fit the line to the bins of the window by least squares:

- TIMESYNC (preferred when the autopilot answers): we send (tc1 = 0, ts1 = our t0); it
  answers (tc1 = its time, ts1 = t0), received at t1. Sample offset = (t0 + t1) / 2 - tc1,
  exact when the link is symmetric, within the round trip / 2 in any case; the best sample
  of a bin is the one with the smallest round trip t1 - t0, and bins whose round trip is
  over twice the window's median stay out of the fit.
- One-way (always): each stamped message gives d = arrival - time_usec = offset + latency,
  latency >= 0. The best sample of a bin is the one with the smallest d - b r (d with the
  present skew taken out), and the fitted line is lowered onto the lowest of them (a lower
  envelope): the offset plus the smallest latency seen, microseconds on loopback.

Until two bins exist the line is flat (b = 0). A remote time that jumps back by more than
a second (autopilot reboot) clears both. Stamps are never put after the arrival instant.

The newest one-way samples bound the offset from above, whichever line is used: offset <= d
for every sample, so a line that lies under the minimum of d (skew taken out) over the
samples that arrived in the last ``RECENT_S`` by more than the window's minimum latency is
stale: the offset rose, a step a window-long fit follows only after the window (PX4 SITL in
lockstep on a loaded machine: its clock stalls and falls behind the wall by 20-250 ms at
a time, 9 s in 80 s at load 24, and the 10 s fit stamped samples up to 470 ms early). So
``offset = max(line, recent minimum - min latency)`` (the min latency: the one-way line
minus the TIMESYNC line, 0 when only one-way exists). The window is in arrival time, so a
stall longer than it leaves no sample from before it. A step down needs no rule: the
lower envelope takes it at the next closed bin, and the stamp is clamped to the arrival
meanwhile.
"""
from __future__ import annotations

import collections
from dataclasses import dataclass

REBOOT_JUMP_NS = 1_000_000_000
#: bins per window (the points of the line fit)
BINS = 20
#: a TIMESYNC answer with a longer round trip is not used (PX4's own MAX_RTT_SAMPLE, 10 ms): its
#: error is up to half of it, and PX4 SITL stalled in lockstep answered 0.4 s late, pulling the
#: TIMESYNC line 200 ms low and the stamps 413 ms early for 2.4 s of a flight [ns]
MAX_RTT_NS = 10_000_000
#: arrival-time span of the newest one-way samples whose minimum floors the offset [s]
#: (module doc): longer follows latency bursts better, shorter a stalling clock
RECENT_S = 0.05


@dataclass
class _Best:
    """The best sample of one bin: its remote time, its offset sample, its score (lower wins)."""
    index: int
    remote_ns: int
    offset_ns: int
    score: float


class _DriftLine:
    """Per-bin best samples over the window and the least-squares line through them."""

    def __init__(self, window_ns: int, lower_envelope: bool) -> None:
        self.bin_ns = max(1, window_ns // BINS)
        self.lower_envelope = lower_envelope
        self.bins: collections.deque[_Best] = collections.deque(maxlen=BINS + 1)
        self.ref_ns = 0
        self.a = 0.0          # offset at ref_ns [ns]
        self.b = 0.0          # skew [ns/ns]
        self.fitted = False

    def add(self, remote_ns: int, offset_ns: int, score: float) -> None:
        idx = remote_ns // self.bin_ns
        last = self.bins[-1] if self.bins else None
        if last is None or idx > last.index:             # a new bin: the one before it closed
            self.bins.append(_Best(idx, remote_ns, offset_ns, score))
            while self.bins[0].index <= idx - BINS:
                self.bins.popleft()
        else:                                             # a sample of the open bin, or a late one
            old = last if idx == last.index else next((p for p in reversed(self.bins) if p.index == idx), None)
            if old is None or score >= old.score:
                return
            old.remote_ns, old.offset_ns, old.score = remote_ns, offset_ns, score
            if idx == last.index and len(self.bins) > 2:
                return                                    # the open bin is not in the fit
        closed = list(self.bins)[:-1]
        self._fit(closed if len(closed) >= 2 else list(self.bins))   # start-up: what there is

    def _usable(self, pts: list[_Best]) -> list[_Best]:
        """TIMESYNC: the samples whose round trip is at most twice the window's median (a
        delayed answer is off by up to half its round trip)."""
        if self.lower_envelope or len(pts) < 4:
            return pts
        med = sorted(p.score for p in pts)[len(pts) // 2]
        return [p for p in pts if p.score <= 2 * med]

    def _fit(self, pts: list[_Best]) -> None:
        """offset = a + b (r - ref): least squares over the bins (flat with one bin), then
        lowered onto the lowest point when it is a lower envelope. The open bin joins only
        at start-up: its best of a few samples would tilt the line."""
        pts = self._usable(pts)
        ref = pts[-1].remote_ns
        xs = [float(p.remote_ns - ref) for p in pts]
        ys = [float(p.offset_ns) for p in pts]
        n = len(pts)
        mx, my = sum(xs) / n, sum(ys) / n
        sxx = sum((x - mx) ** 2 for x in xs)
        b = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sxx if n >= 2 and sxx > 0 else 0.0
        a = my - b * mx
        if self.lower_envelope:
            a += min(y - (a + b * x) for x, y in zip(xs, ys, strict=True))
        self.ref_ns, self.a, self.b, self.fitted = ref, a, b, True

    def at(self, remote_ns: int) -> int | None:
        if not self.fitted:
            return None
        return int(round(self.a + self.b * (remote_ns - self.ref_ns)))

    def clear(self) -> None:
        self.bins.clear()
        self.a = self.b = 0.0
        self.fitted = False


class _RecentMin:
    """Sliding minimum of the one-way samples that arrived in the last ``span_ns``, skew
    taken out: ``at(r) = min_i (d_i + b (r - r_i))`` (a monotonic deque of d_i - b r_i)."""

    def __init__(self, span_ns: int) -> None:
        self.span_ns = span_ns
        self._q: collections.deque[tuple[int, int, float]] = collections.deque()   # (arrival, remote, key)
        self._b = 0.0

    def add(self, remote_ns: int, arrival_ns: int, skew: float) -> None:
        d_ns = arrival_ns - remote_ns
        if skew != self._b:                       # a new fit: the keys are re-based on its skew
            db = self._b - skew
            self._q = collections.deque((a, r, k + db * r) for a, r, k in self._q)
            self._b = skew
        key = d_ns - skew * remote_ns
        q = self._q
        while q and q[-1][2] >= key:
            q.pop()
        q.append((arrival_ns, remote_ns, key))
        while q[0][0] < arrival_ns - self.span_ns:
            q.popleft()

    def at(self, remote_ns: int) -> float | None:
        return self._q[0][2] + self._b * remote_ns if self._q else None

    def clear(self) -> None:
        self._q.clear()


class ClockOffset:
    """See the module doc. Times in ns; ``offset_ns()`` is None until a first sample."""

    def __init__(self, window_s: float = 10.0) -> None:
        w = int(window_s * 1e9)
        self._oneway = _DriftLine(w, lower_envelope=True)
        self._timesync = _DriftLine(w, lower_envelope=False)
        self._recent = _RecentMin(int(RECENT_S * 1e9))
        self._last_remote: int | None = None
        self._last_map: dict[str, tuple[int, int]] = {}   # per stream: (remote, stack) of its latest remote time
        self.resets = 0
        self.slow_timesync = 0
        self.source = "none"

    def _check_reboot(self, remote_ns: int) -> None:
        if self._last_remote is not None and remote_ns < self._last_remote - REBOOT_JUMP_NS:
            self.reset()
            self.resets += 1
        self._last_remote = remote_ns

    def reset(self) -> None:
        """Forget everything (a reboot, or a new connection to the autopilot)."""
        self._oneway.clear()
        self._timesync.clear()
        self._recent.clear()
        self._last_remote = None
        self._last_map = {}

    def one_way(self, remote_ns: int, arrival_ns: int) -> None:
        """A stamped message: the autopilot's sample time and our arrival time [ns]."""
        self._check_reboot(remote_ns)
        d = arrival_ns - remote_ns
        line = self._oneway
        line.add(remote_ns, d, d - line.b * (remote_ns % line.bin_ns))   # d with the skew taken out
        self._recent.add(remote_ns, arrival_ns, self.skew)

    def timesync(self, remote_ns: int, sent_ns: int, received_ns: int) -> None:
        """An answer to our TIMESYNC request sent at ``sent_ns``, received at ``received_ns``;
        one whose round trip exceeds MAX_RTT_NS is not used (counted in ``slow_timesync``)."""
        if received_ns < sent_ns:
            return
        if received_ns - sent_ns > MAX_RTT_NS:
            self.slow_timesync += 1
            return
        self._check_reboot(remote_ns)
        self._timesync.add(remote_ns, (sent_ns + received_ns) // 2 - remote_ns, float(received_ns - sent_ns))

    @property
    def skew(self) -> float:
        """The fitted rate of the offset [ns of offset per ns of autopilot time]."""
        line = self._timesync if self._timesync.fitted else self._oneway
        return line.b

    def offset_ns(self, remote_ns: int | None = None) -> int | None:
        """The offset at autopilot time ``remote_ns`` (default: the latest sample's)."""
        r = self._last_remote if remote_ns is None else remote_ns
        if r is None:
            self.source = "none"
            return None
        oneway, ts, recent = self._oneway.at(r), self._timesync.at(r), self._recent.at(r)
        off = ts if ts is not None else oneway
        self.source = "none" if off is None else ("timesync" if ts is not None else "one_way")
        if off is None or recent is None:
            return off
        min_latency = max(0, oneway - ts) if ts is not None and oneway is not None else 0
        return max(off, int(round(recent)) - min_latency)

    def to_stack(self, remote_ns: int, arrival_ns: int, stream: str = "") -> int:
        """Stack time of an autopilot stamp (arrival time when no estimate yet), never after
        the arrival, and increasing with the remote time within a ``stream`` (one message
        type): a later sample is never mapped before an earlier one (a falling offset would
        reorder them, and fusion drops an IMU or attitude sample older than the one before
        it), at worst 1 ns after it."""
        off = self.offset_ns(remote_ns)
        out = arrival_ns if off is None else min(remote_ns + off, arrival_ns)
        last = self._last_map.get(stream)
        if last is not None and remote_ns > last[0] and out <= last[1]:
            out = last[1] + 1
        if last is None or remote_ns >= last[0]:
            self._last_map[stream] = (remote_ns, out)
        return out
