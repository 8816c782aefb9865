"""A node process settles its heap before it serves: what setup left is collected once and
frozen, so the cyclic collector never scans it again in flight."""
from __future__ import annotations

import gc
import weakref

from services.runtime.node_lifecycle import settle_heap


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_settle_heap_collects_the_start_up_garbage_then_freezes_the_rest():
    before = gc.get_freeze_count()      # a node served in this test process may have frozen already
    kept = [_Cycle() for _ in range(100)]
    dropped = [weakref.ref(_Cycle()) for _ in range(100)]   # a setup's garbage: cycles nobody holds
    try:
        settle_heap()
        assert all(r() is None for r in dropped)
        assert gc.get_freeze_count() >= before + len(kept)
    finally:
        gc.unfreeze()
