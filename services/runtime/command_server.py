"""Commands of one node on ``cf/<vehicle>/cmd/<service>`` (DESIGN.md §3).

The runtime answers ``ping`` and ``shutdown`` itself and hands every other verb to the
node's ``on_command``. A sender retries until answered, so each request id is acted on
once: a retry of an answered request gets the same reply again, a retry of a pending
(``DEFERRED``) one gets nothing until the node replies.
"""
from __future__ import annotations

from collections.abc import Callable

import msgspec

from schemas.messages import Command, CommandReply

#: command request ids remembered to answer retries without acting twice
COMMANDS_REMEMBERED = 256
#: ``on_command`` returns this to answer later with ``Node.reply`` (e.g. after a device's ack)
DEFERRED = ("deferred", "")

Handler = Callable[[Command], "tuple[bool, str] | None"]


class CommandServer:
    """Dispatch and retry memory; ``send`` publishes a reply, ``stop`` ends the node."""

    def __init__(self, service: str, handler: Handler, send: Callable[[CommandReply], None],
                 now_ns: Callable[[], int], stop: Callable[[], None]) -> None:
        self.service, self.handler, self.send, self.now_ns, self.stop = service, handler, send, now_ns, stop
        self._answered: dict[int, CommandReply | None] = {}  # request_id -> reply (None: pending)

    def on_message(self, cmd: Command) -> None:
        if cmd.target not in (self.service, "*"):
            return
        if cmd.request_id in self._answered:  # a sender's retry: act once, answer again
            reply = self._answered[cmd.request_id]
            if reply is not None:  # a copy: a put message is never put again (its seq is set)
                self.send(msgspec.structs.replace(reply))
            return
        self._answered[cmd.request_id] = None
        while len(self._answered) > COMMANDS_REMEMBERED:
            self._answered.pop(next(iter(self._answered)))
        if cmd.verb == "ping":
            ok, text = True, "pong"
        elif cmd.verb == "shutdown":
            ok, text = True, "shutting down"
        else:
            result = self.handler(cmd)
            if result is DEFERRED:
                return
            ok, text = result if result is not None else (False, f"unknown verb {cmd.verb!r}")
        self.reply(cmd, ok, text)
        if cmd.verb == "shutdown":
            self.stop()

    def reply(self, cmd: Command, ok: bool, text: str) -> None:
        reply = CommandReply(stamp_ns=self.now_ns(), request_id=cmd.request_id, ok=ok, message=text)
        self._answered[cmd.request_id] = reply
        self.send(reply)
