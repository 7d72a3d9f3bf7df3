"""How many model requests run at once: all callers together, and each caller.

A request that passed the body limit and the cost limits still holds memory
(its parsed body, its arrays) and CPU until it is answered. Bounding how many
are in progress bounds both, whatever the clients do: all together
(``GNET_MAX_INFLIGHT``) and one caller's (``GNET_CALLER_MAX_INFLIGHT``), so
that one caller sending as fast as it can takes its share and leaves the
rest to the others. One more is shed at once with
:class:`~service.failures.Overloaded` (503 and ``Retry-After``) instead of
queueing without end. Only model work is counted (predict, embed, v2 infer,
sequence steps, on every transport); health, metadata and metrics are never
shed, so probes keep answering under load.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar

from service.failures import Overloaded

RETRY_AFTER_S = 1.0

# The caller whose admitted request the current task runs (None: none). The predict path
# (service/batching.py) reads it, so model work that bypassed admission is counted.
_admitted: ContextVar[str | None] = ContextVar("gnet_admitted", default=None)


def admitted_caller() -> str | None:
    """The caller of the admitted request this task is running, if any."""
    return _admitted.get()


class Admission:
    def __init__(self, limit: int, per_caller: int) -> None:
        self.limit = limit
        self.per_caller = per_caller
        self.inflight = 0
        self._by_caller: dict[str, int] = {}

    def check(self, caller: str) -> None:
        """:class:`Overloaded` if ``caller`` could not be admitted now (a request refused
        from its headers, before its body is read); takes nothing."""
        self._refusal(caller)

    @contextmanager
    def admit(self, caller: str) -> Iterator[None]:
        """Hold one place for the block; :class:`Overloaded` if none is free.

        Counted on the event loop (no lock needed: no await between test and increment).
        """
        mine = self._refusal(caller)
        self.inflight += 1
        self._by_caller[caller] = mine + 1
        token = _admitted.set(caller)
        try:
            yield
        finally:
            _admitted.reset(token)
            self.inflight -= 1
            left = self._by_caller[caller] - 1
            if left:
                self._by_caller[caller] = left
            else:
                del self._by_caller[caller]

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
