"""Estimates held until their release instant (stamp + delta, or + the compute time):
a heap by release time, oldest out first, bounded (the oldest is dropped and counted)."""
from __future__ import annotations

import heapq

from schemas.messages import VoEstimate


class ReleaseQueue:
    """push(release_ns, est); due(now_ns) -> estimates whose release_ns <= now_ns, oldest first."""

    def __init__(self, max_pending: int | None = None) -> None:
        self.max_pending = max_pending
        self.dropped = 0
        self._heap: list[tuple[int, int, VoEstimate]] = []

    def push(self, release_ns: int, est: VoEstimate) -> None:
        heapq.heappush(self._heap, (int(release_ns), est.frame_seq, est))
        while self.max_pending is not None and len(self._heap) > self.max_pending:
            heapq.heappop(self._heap)
            self.dropped += 1

    def due(self, now_ns: int) -> list[VoEstimate]:
        out = []
        while self._heap and self._heap[0][0] <= now_ns:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_release_ns(self) -> int | None:
        return self._heap[0][0] if self._heap else None
