"""Which model request runs next: bounded places, and turns shared fairly by cost.

A request that passed the body limit and the cost limits still holds memory
and CPU until it is answered. So two bounds, as before: requests in progress
at once, all callers together (``GNET_MAX_INFLIGHT``) and one caller's
(``GNET_CALLER_MAX_INFLIGHT``); one more is shed at once with
:class:`~service.failures.Overloaded` (503 and ``Retry-After``). Only model work
is counted (predict, embed, v2 infer, sequence steps, on every transport);
health, metadata and metrics are never shed, so probes keep answering.

Of the admitted requests at most ``GNET_RUNNING_REQUESTS`` run at once (read
their body, parse, featurize, run the model); the others wait for a turn, and
turns go by **start-time fair queueing** over per-caller queues (Goyal, Vin and
Cheng, SIGCOMM 1996): a request of cost *w* from caller *c* gets the start tag
*S = max(V, F_c)* and moves *F_c* to *S + w*, where *V* is the start tag of the
request that last got a turn; the smallest tag goes next. Cost is in work units
known before any parsing (a request's bytes). So each caller
with work waiting gets an equal share of the turns by cost, whatever the rate it
sends at: a heavy caller's requests queue behind its own earlier ones, and a
light caller's next request goes ahead of them. A queued request has read
nothing (its body waits in the socket), so waiting costs no CPU.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager, contextmanager
from contextvars import ContextVar

from service.failures import Overloaded

RETRY_AFTER_S = 1.0
BYTES_PER_UNIT = 1024  # a request's cost before it is parsed: a work unit per KiB, at least 1

# The caller whose admitted request the current task runs (None: none). The predict path
# (service/batching.py, given this reader by assembly.py) reads it, so model work that
# bypassed admission is counted.
_admitted: ContextVar[str | None] = ContextVar("gnet_admitted", default=None)


# The admission whose turn the current task holds (None: none), for waiting_on_model().
_holder: ContextVar[Admission | None] = ContextVar("gnet_turn_holder", default=None)


@contextmanager
def waiting_on_model() -> Iterator[None]:
    """While the current request waits for its micro-batch (onnxruntime's, on another
    thread: no CPU of its own), its turn is lent to the next request waiting, so that
    many requests' steps are prepared and meet in one model call; it takes a place back,
    without waiting, when its answer comes (the cap is passed only by requests finishing)."""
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
    """The cost of a request from its size alone (what is known before its body is read)."""
    return 1.0 + size / BYTES_PER_UNIT


class Admission:
    """In-flight bounds, and the fair queue of turns (see the module docstring)."""

    def __init__(self, limit: int, per_caller: int, running: int | None = None) -> None:
        self.limit = limit
        self.per_caller = per_caller
        self.running_limit = running or limit
        self.inflight = 0
        self.running = 0
        self._by_caller: dict[str, int] = {}
        self._finish: dict[str, float] = {}  # F_c: the finish tag of c's last request
        self._virtual = 0.0  # V: the start tag of the request that last got its turn
        self._queue: list[tuple[float, int, asyncio.Future[None]]] = []
        self._order = itertools.count()

    def check(self, caller: str) -> None:
        """:class:`Overloaded` if ``caller`` could not be admitted now (a request refused
        from its headers, before its body is read); takes nothing."""
        self._refusal(caller)

    def waiting(self) -> int:
        """Admitted requests waiting for their turn."""
        return sum(1 for _, _, future in self._queue if not future.done())

    @asynccontextmanager
    async def admit(self, caller: str, cost: float = 1.0) -> AsyncIterator[None]:
        """Hold one place for the block, which starts once this request's turn has come
        (``cost`` work units long); :class:`Overloaded` at once if no place is free."""
        mine = self._refusal(caller)  # no await between test and increment: no lock needed
        self.inflight += 1
        self._by_caller[caller] = mine + 1
        start = max(self._virtual, self._finish.get(caller, 0.0))
        self._finish[caller] = start + max(cost, 0.0)
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        try:
            heapq.heappush(self._queue, (start, next(self._order), future))
            self._next_turn()
            if not future.done():
                await future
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
            self._leave(caller)
            self._next_turn()

    def _next_turn(self) -> None:
        """Turns to the smallest start tags while places are free (the granter counts the
        place taken, so one release never wakes two requests for one place)."""
        while self._queue and self.running < self.running_limit:
            start, _, future = heapq.heappop(self._queue)
            if future.done():  # its request was cancelled while it waited
                continue
            self._virtual = max(self._virtual, start)
            self.running += 1
            future.set_result(None)

    def _leave(self, caller: str) -> None:
        self.inflight -= 1
        left = self._by_caller[caller] - 1
        if left:
            self._by_caller[caller] = left
            return
        del self._by_caller[caller]
        if self._finish.get(caller, 0.0) <= self._virtual:
            del self._finish[caller]  # idle and caught up: it starts afresh at V next time

    def _refusal(self, caller: str) -> int:
        """The caller's requests in progress; :class:`Overloaded` if no place is free."""
        mine = self._by_caller.get(caller, 0)
        if mine >= self.per_caller:
            raise Overloaded(
                f"caller {caller} has {mine} requests in progress: its limit "
                f"GNET_CALLER_MAX_INFLIGHT = {self.per_caller} is reached; retry shortly",
                retry_after_s=RETRY_AFTER_S,
            )
        if self.inflight >= self.limit:
            raise Overloaded(
                f"the server is at its limit of model requests in progress, GNET_MAX_INFLIGHT "
                f"= {self.limit}; retry shortly",
                retry_after_s=RETRY_AFTER_S,
            )
        return mine
