"""The finish tags of start-time fair queueing, and when each may be forgotten.

A caller's finish tag *F_c* is what makes its next request wait behind its own
earlier ones (:mod:`service.dataplane.admission`). Once the caller is idle
and the virtual time *V* has reached *F_c*, its next request would start at
*V* whatever *F_c* says, so the tag carries nothing and is dropped. A caller
served without contention leaves with *F_c* above *V*; such idle tags wait in
a heap ordered by tag and go as *V* passes them, all of them when a busy
period ends (nothing queued, nothing running: *V* jumps to the largest tag,
as SFQ's virtual time does when the server goes idle), and the smallest first
past ``MAX_TAGS``. Callers are client addresses by default: without this,
every address ever seen would stay in memory.
"""

from __future__ import annotations

import heapq

MAX_TAGS = 10_000  # idle callers whose tags are kept above V; past it the smallest go


class FairTags:
    """*V*, and *F_c* for the callers that have one."""

    def __init__(self, max_idle: int = MAX_TAGS) -> None:
        self.virtual = 0.0  # V: the start tag of the request that last got its turn
        self.finish: dict[str, float] = {}  # F_c
        self.max_idle = max_idle
        self._idle: set[str] = set()
        self._heap: list[tuple[float, str]] = []  # (F_c when it went idle, c); some stale

    def __len__(self) -> int:
        return len(self.finish)

    def arrive(self, caller: str, cost: float) -> float:
        """The start tag of ``caller``'s new request of ``cost``; its finish tag moves on."""
        self._idle.discard(caller)
        start = max(self.virtual, self.finish.get(caller, 0.0))
        self.finish[caller] = start + cost
        return start

    def give_back(self, caller: str, cost: float) -> None:
        """A request of ``caller`` left before its turn: what it would have cost is not
        counted against the caller's later requests."""
        if caller in self.finish:
            self.finish[caller] = max(self.virtual, self.finish[caller] - cost)

    def advance(self, start: float) -> None:
        """A request of start tag ``start`` got its turn: V moves, idle tags it passed go."""
        self.virtual = max(self.virtual, start)
        while self._heap and self._heap[0][0] <= self.virtual:
            _, caller = heapq.heappop(self._heap)
            self._forget_if_caught_up(caller)

    def idle(self, caller: str) -> None:
        """``caller`` holds no place any more."""
        tag = self.finish.get(caller)
        if tag is None:
            return
        if tag <= self.virtual:
            del self.finish[caller]
            return
        self._idle.add(caller)
        heapq.heappush(self._heap, (tag, caller))
        while len(self._idle) > self.max_idle:
            _, oldest = heapq.heappop(self._heap)
            if oldest in self._idle:  # the smallest tag: the nearest to V, least to lose
                self._idle.discard(oldest)
                del self.finish[oldest]
        if len(self._heap) > 4 * self.max_idle:  # stale entries of callers gone active
            self._heap = [(self.finish[c], c) for c in self._idle]
            heapq.heapify(self._heap)

    def busy_period_ended(self) -> None:
        """Nothing queued and nothing running: every tag is at most the new V."""
        if self.finish:
            self.virtual = max(self.virtual, *self.finish.values())
            self.finish.clear()
        self._idle.clear()
        self._heap.clear()

    def _forget_if_caught_up(self, caller: str) -> None:
        if caller in self._idle and self.finish.get(caller, self.virtual + 1) <= self.virtual:
            self._idle.discard(caller)
            del self.finish[caller]
