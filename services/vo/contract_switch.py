"""The contract switch rule (DESIGN.md §5): a Contract (mode m, from_frame_seq k) makes
frame k and every later frame use mode m; frames before k keep the current mode. The newest
request replaces one not yet applied. The VO and the injected estimator both use it."""
from __future__ import annotations

from collections.abc import Container


class ContractSwitch:
    """``request(mode_id, from_frame_seq)``; ``mode_for(frame_seq) -> mode_id`` per frame, in
    frame order. ``switches`` counts the frames at which the mode actually changed."""

    def __init__(self, initial_mode_id: int, known_modes: Container[int]) -> None:
        if initial_mode_id not in known_modes:
            raise KeyError(f"unknown mode {initial_mode_id}")
        self.mode_id = initial_mode_id
        self.known_modes = known_modes
        self.pending: tuple[int, int] | None = None
        self.switches = 0

    def request(self, mode_id: int, from_frame_seq: int = 0) -> None:
        """Use ``mode_id`` for frames with seq >= from_frame_seq (KeyError if unknown)."""
        if mode_id not in self.known_modes:
            raise KeyError(f"unknown mode {mode_id}")
        self.pending = (mode_id, from_frame_seq)

    def mode_for(self, frame_seq: int) -> int:
        """The mode of frame ``frame_seq``, applying a pending request that has come due."""
        if self.pending is not None and frame_seq >= self.pending[1]:
            if self.pending[0] != self.mode_id:
                self.switches += 1
            self.mode_id = self.pending[0]
            self.pending = None
        return self.mode_id
