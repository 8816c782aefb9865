"""A named in-process byte pipe for MAVLink between the bridge and the sim in lockstep
(URL ``inproc:<name>``, e.g. ``inproc:v1-fcu``). It carries the real MAVLink 2 bytes each
side packs and parses with pymavlink, so signing, CRC and parsing run as on UDP or TCP.

``endpoint(name, side)`` gives one end (side "autopilot" or "companion"); the pair is
created on first use. ``send`` hands the bytes to the other end's receiver at once (give
it a ``Node.input_queue`` push: the executor then delivers them at the current stack
time, in FIFO order). Bytes sent before the other end has a receiver wait for it (at
most ``BACKLOG`` sends; older ones are dropped and counted, as a link would lose them).
No thread, no socket, no zenoh.
"""
from __future__ import annotations

import collections
from collections.abc import Callable

SIDES = ("autopilot", "companion")
#: sends kept for an end that has no receiver yet
BACKLOG = 4096

Receiver = Callable[[bytes], object]


class PipeError(ValueError):
    """A bad pipe name or side, or a side taken twice."""


class PipeEnd:
    """One side of a pipe. ``sent`` / ``dropped`` count this side's sends."""

    def __init__(self, pipe: _Pipe, side: str) -> None:
        self.pipe, self.side = pipe, side
        self.receiver: Receiver | None = None
        self.backlog: collections.deque[bytes] = collections.deque()
        self.closed = False
        self.sent = self.dropped = 0

    @property
    def peer(self) -> PipeEnd:
        return self.pipe.ends[SIDES[1 - SIDES.index(self.side)]]

    def set_receiver(self, push: Receiver) -> None:
        """Where the other side's bytes go from now on (the backlog first, in order)."""
        self.receiver = push
        while self.backlog:
            push(self.backlog.popleft())

    def send(self, data: bytes) -> None:
        peer = self.peer
        if self.closed or peer.closed:
            self.dropped += 1
            return
        self.sent += 1
        if peer.receiver is not None:
            peer.receiver(data)
            return
        if len(peer.backlog) >= BACKLOG:
            peer.backlog.popleft()
            self.dropped += 1
        peer.backlog.append(data)

    def close(self) -> None:
        self.closed = True
        self.receiver = None
        self.backlog.clear()


class _Pipe:
    def __init__(self, name: str) -> None:
        self.name = name
        self.ends = {side: PipeEnd(self, side) for side in SIDES}
        self.taken: set[str] = set()


_pipes: dict[str, _Pipe] = {}


def parse_url(url: str) -> str | None:
    """The pipe name of an ``inproc:NAME`` URL, else None (not an in-process link)."""
    if not url.startswith("inproc:"):
        return None
    name = url[len("inproc:"):]
    if not name:
        raise PipeError(f"MAVLink URL {url!r}: inproc needs a name, e.g. inproc:v1-fcu")
    return name


def endpoint(name: str, side: str) -> PipeEnd:
    """The ``side`` end of pipe ``name`` (created on first use); each side once per pipe."""
    if side not in SIDES:
        raise PipeError(f"pipe {name!r}: side must be one of {SIDES}, got {side!r}")
    pipe = _pipes.get(name)
    if pipe is None:
        pipe = _pipes[name] = _Pipe(name)
    if side in pipe.taken:
        raise PipeError(f"pipe {name!r}: the {side} end is already in use")
    pipe.taken.add(side)
    return pipe.ends[side]


def reset() -> None:
    """Forget every pipe (LockstepStack.close calls it; the next stack starts afresh)."""
    for pipe in _pipes.values():
        for end in pipe.ends.values():
            end.close()
    _pipes.clear()
