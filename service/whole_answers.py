"""A response's head written together with its first body bytes, in one write.

uvicorn writes an answer's status line and headers as soon as the app starts
the response, and its body in a second write. Between the two the event loop
may wait on the GIL for a worker thread (a switch interval is 5 ms), so a
replica killed at that moment leaves its proxy holding a head with a
``Content-Length`` and no body: the proxy has already passed the head on, it
cannot replay the request elsewhere, and the client gets half an answer. Held
until the body comes, the head leaves in the same write (one segment for any
answer under the MSS), so a dying replica leaves either a whole answer or
none, and none is what haproxy's ``retry-on empty-response`` replays. It also
spares each answer a system call.
"""

from __future__ import annotations

import asyncio
import weakref
from typing import Any


class HeadWithBody:
    """One request's view of its connection: the head held until the next write.

    ``started`` tells whether the response has started, so that what is
    written before it (``100 Continue``) goes out at once. :meth:`flush` sends
    a held head on its own: a body-less answer (``HEAD``) when it completes.
    A connection closed with a head still held (the app failed after starting
    its answer) drops it: a head without its body is no answer, while nothing
    at all is what a proxy replays on another replica.
    """

    __slots__ = ("_head", "_passed", "_started", "_transport")

    def __init__(self, transport: asyncio.Transport, started: Any) -> None:
        self._transport = transport
        self._started = started
        self._head: bytes | None = None
        self._passed = False

    def write(self, data: bytes) -> None:
        if self._head is not None:
            head, self._head = self._head, None
            self._transport.writelines((head, data))
        elif not self._passed and self._started():
            self._head, self._passed = bytes(data), True
        else:
            self._transport.write(data)

    def flush(self) -> None:
        if self._head is not None:
            head, self._head = self._head, None
            self._transport.write(head)

    def close(self) -> None:
        self._head = None  # a head whose body never came is no answer: nothing, replayable
        self._transport.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._transport, name)


def hold_heads(cycle: Any) -> None:
    """Give uvicorn's request cycle a :class:`HeadWithBody` in place of its transport.

    The writer reads the cycle through a weak reference: a strong one would make the
    cycle, its writer and the writer's callback a reference cycle, so that every
    request's cycle (its scope, its body, up to a megabyte) outlived its answer until
    the cyclic garbage collector found it (10 objects a request, each one more for every
    collection to walk)."""
    own = weakref.ref(cycle)

    def started() -> bool:
        alive = own()
        return alive is not None and bool(alive.response_started)

    writer = HeadWithBody(cycle.transport, started)
    cycle.transport = writer
    completed = cycle.on_response

    def on_response() -> None:
        writer.flush()
        completed()

    cycle.on_response = on_response
