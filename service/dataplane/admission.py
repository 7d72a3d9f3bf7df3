"""Which model request runs next: bounded places, and turns shared fairly by cost.

A request that passed the body limit and the cost limits still holds memory
and CPU until it is answered. So two bounds: one caller's requests in
progress (``GNET_CALLER_MAX_INFLIGHT``), counted from its headers on — a wait
on its byte rate and its body's reading included, so a caller in debt cannot
open waits without end — and the requests in progress of all callers
together (``GNET_MAX_INFLIGHT``), counted once a body is complete, so a slow
body costs its own caller's places only. One more is shed at once with
:class:`~service.failures.Overloaded` (503 and ``Retry-After``). Only model work
is counted (predict, embed, v2 infer, sequence steps, on every transport);
health, metadata and metrics are never shed, so probes keep answering.

Of the admitted requests at most ``GNET_RUNNING_REQUESTS`` run at once (read
their body, parse, featurize, run the model); the others wait for a turn, and
turns go by **start-time fair queueing** over per-caller queues (Goyal, Vin and
Cheng, SIGCOMM 1996): a request of cost *w* from caller *c* gets the start tag
*S = max(V, F_c)* and moves *F_c* to *S + w*, where *V* is the start tag of the
request that last got a turn; the smallest tag goes next. Cost is in work units
known before any parsing (a request's inflated bytes). So each caller with
work waiting gets an equal share of the turns by cost, whatever the rate it
sends at. A request that leaves while queued gives its cost back. A caller's
tag is forgotten once it is idle and *V* has passed it (it would start at *V*
anyway), at the end of a busy period, and past ``MAX_TAGS`` idle callers, so
one-off callers (peer addresses) leave nothing behind.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from contextvars import ContextVar
from typing import Any

from service.dataplane.fair_tags import FairTags
from service.failures import ClientGone, Overloaded

RETRY_AFTER_S = 1.0
BYTES_PER_UNIT = 1024  # a request's cost before it is parsed: a work unit per KiB, at least 1

# The caller whose admitted request the current task runs (None: none). The predict path
# (service/batching.py, given this reader by assembly.py) reads it, so model work that
# bypassed admission is counted.
_admitted: ContextVar[str | None] = ContextVar("gnet_admitted", default=None)

# The admission whose turn the current task holds (None: none), for turn_lent().
_holder: ContextVar[Admission | None] = ContextVar("gnet_turn_holder", default=None)


@contextmanager
def turn_lent() -> Iterator[None]:
    """While the current request waits on something that uses no CPU of its own (its
    micro-batch, run by onnxruntime on another thread; its sequence's lock, held by an
    earlier step), its turn is lent to the next request waiting; it takes a place back,
    without waiting, when the wait ends (the cap is passed only by requests finishing)."""
    admission = _holder.get()
    if admission is None:
        yield
        return
    _holder.set(None)  # lent once: a nested wait lends nothing more
    admission.running -= 1
    admission._next_turn()
    try:
        yield
    finally:
        admission.running += 1
        _holder.set(admission)


def admitted_caller() -> str | None:
    """The caller of the admitted request this task is running, if any."""
    return _admitted.get()


def cost_of_bytes(size: int) -> float:
    """The cost of a request from its size alone (what is known before its body is parsed)."""
    return 1.0 + size / BYTES_PER_UNIT


class Admission:
    """In-flight bounds, and the fair queue of turns (see the module docstring)."""

    def __init__(self, limit: int, per_caller: int, running: int | None = None) -> None:
        self.limit = limit
        self.per_caller = per_caller
        self.running_limit = running or limit
        self.inflight = 0  # requests admitted with a complete body, all callers together
        self.running = 0
        self._by_caller: dict[str, int] = {}  # places held, from the headers on
        self.tags = FairTags()
        self._queue: list[tuple[float, int, asyncio.Future[None]]] = []
        self._order = itertools.count()

    def waiting(self) -> int:
        """Admitted requests waiting for their turn."""
        return sum(1 for _, _, future in self._queue if not future.done())

    @contextmanager
    def place(self, caller: str) -> Iterator[None]:
        """One of ``caller``'s places, held for the block (:meth:`take_place`)."""
        self.take_place(caller)
        try:
            yield
        finally:
            self.release_place(caller)

    def take_place(self, caller: str) -> None:
        """One of ``caller``'s places, from its headers (its wait on the byte rate, its
        body's reading) to its answer; :class:`Overloaded` at once if the caller has none
        free, or the server is full now. :meth:`release_place` gives it back."""
        mine = self._caller_refusal(caller)
        self._server_refusal()
        self._by_caller[caller] = mine + 1

    def release_place(self, caller: str) -> None:
        left = self._by_caller[caller] - 1
        if left:
            self._by_caller[caller] = left
        else:
            del self._by_caller[caller]
            self.tags.idle(caller)

    @asynccontextmanager
    async def turn(
        self, caller: str, cost: float = 1.0, gone: Callable[[], Awaitable[Any]] | None = None
    ) -> AsyncIterator[None]:
        """Within :meth:`place`: one of the server's places, then the block once this
        request's turn has come (``cost`` work units long). :class:`Overloaded` at once if
        the server is full; :class:`ClientGone` if ``gone()`` returns while it waits (its
        client left: it never runs, and its cost is given back). ``gone`` is only called
        when the request has to wait, so a turn given at once costs no watcher."""
        self._server_refusal()  # no await between test and increment: no lock needed
        self.inflight += 1
        cost = max(cost, 0.0)
        start = self.tags.arrive(caller, cost)
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        try:
            heapq.heappush(self._queue, (start, next(self._order), future))
            self._next_turn()
            if not future.done():
                await (future if gone is None else _first(future, gone))
            if not future.done():
                raise ClientGone("the client left while its request waited for a turn")
            token, holding = _admitted.set(caller), _holder.set(self)
            try:
                yield
            finally:
                _holder.reset(holding)
                _admitted.reset(token)
        finally:
            if future.done() and not future.cancelled():
                self.running -= 1  # its turn came (also when cancelled right after)
            else:
                future.cancel()  # left while waiting: its queue entry is skipped
                self.tags.give_back(caller, cost)
            self.inflight -= 1
            self._next_turn()

    @asynccontextmanager
    async def admit(self, caller: str, cost: float = 1.0) -> AsyncIterator[None]:
        """A place and a turn, for a request whose body is already whole (gRPC, a
        WebSocket message)."""
        with self.place(caller):
            async with self.turn(caller, cost):
                yield

    def _next_turn(self) -> None:
        """Turns to the smallest start tags while places are free (the granter counts the
        place taken, so one release never wakes two requests for one place)."""
        while self._queue and self.running < self.running_limit:
            start, _, future = heapq.heappop(self._queue)
            if future.done():  # its request was cancelled while it waited
                continue
            self.tags.advance(start)
            self.running += 1
            future.set_result(None)
        if self.inflight == 0:  # lent turns are still in flight: not idle yet
            self.tags.busy_period_ended()

    def _caller_refusal(self, caller: str) -> int:
        """The caller's places held; :class:`Overloaded` if none is free."""
        mine = self._by_caller.get(caller, 0)
        if mine >= self.per_caller:
            raise Overloaded(
                f"caller {caller} has {mine} requests in progress: its limit "
                f"GNET_CALLER_MAX_INFLIGHT = {self.per_caller} is reached; retry shortly",
                retry_after_s=RETRY_AFTER_S,
            )
        return mine

    def _server_refusal(self) -> None:
        if self.inflight >= self.limit:
            raise Overloaded(
                f"the server is at its limit of model requests in progress, GNET_MAX_INFLIGHT "
                f"= {self.limit}; retry shortly",
                retry_after_s=RETRY_AFTER_S,
            )


async def _first(turn: asyncio.Future[None], gone: Callable[[], Awaitable[Any]]) -> None:
    """Until the turn comes or the client has gone, whichever is first."""
    watcher = asyncio.ensure_future(gone())
    try:
        await asyncio.wait({turn, watcher}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        watcher.cancel()
