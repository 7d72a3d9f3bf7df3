"""The table of live sequences: keyed by (caller, model, sequence id), ordered by last use,
with why the others are gone, and the caps they are admitted under.

* Idle timeout (``GNET_SEQUENCE_IDLE_S``): a sequence untouched that long is
  expired by :meth:`SequenceTable.sweep` (a background task) or when next
  looked up; the clock is injectable, so tests move time instead of sleeping.
* Why not live: ended and expired ids are remembered (a bounded table), so a
  step for them says which, and an id never seen says "never started".
* Caps (:mod:`service.sequences.holdings`): a start or a growth past one is
  refused with :class:`~service.failures.TooManySequences` (429) after the
  idle ones were expired to make room — a live sequence is never evicted.

The steps themselves are :mod:`service.sequences.engine`'s.
"""

from __future__ import annotations

import asyncio
import time
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractContextManager, asynccontextmanager, nullcontext
from dataclasses import dataclass, field

from service.failures import SequenceUnknown, TooManySequences
from service.metrics import Metrics
from service.predictors import SequenceState
from service.runtime import LoadedModel
from service.sequences.holdings import Holdings
from service.sequences.steps import state_bytes

FORGET_AFTER = 100_000  # ended / expired ids remembered for their reason
Key = tuple[str, str, str]  # caller, model, sequence id


@dataclass(eq=False)
class LiveSequence:
    model: LoadedModel
    state: SequenceState
    last_used: float
    bytes: int = 0
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    gone: str | None = None  # why it stopped being live, once it has

    @asynccontextmanager
    async def held(
        self, lend: Callable[[], AbstractContextManager[None]] = nullcontext
    ) -> AsyncIterator[None]:
        """The sequence's lock for the block; a step that must wait for an earlier step of
        the same sequence lends its turn meanwhile (``lend``: the admission's), so steps
        queued on one sequence do not hold every turn while one of them runs."""
        if self.lock.locked():
            with lend():
                await self.lock.acquire()
        else:
            await self.lock.acquire()
        try:
            yield
        finally:
            self.lock.release()


class SequenceTable:
    def __init__(
        self,
        metrics: Metrics,
        holdings: Holdings,
        idle_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.metrics = metrics
        self.holdings = holdings
        self.idle_s = idle_s
        self.clock = clock
        self._live: OrderedDict[Key, LiveSequence] = OrderedDict()  # oldest use first
        self._gone: OrderedDict[Key, str] = OrderedDict()

    def __len__(self) -> int:
        return len(self._live)

    def versions(self) -> set[tuple[str, int]]:
        """(model, version) of every live sequence (copied: the cache's thread calls it)."""
        return {(e.model.name, e.model.version) for e in list(self._live.values())}

    def forget(self, key: Key, entry: LiveSequence, reason: str) -> None:
        if self._live.get(key) is entry:
            self._remove(key, entry)
        entry.gone = reason
        self._gone[key] = reason
        self._gone.move_to_end(key)
        while len(self._gone) > FORGET_AFTER:
            self._gone.popitem(last=False)
        counter = (
            self.metrics.sequences_ended if reason == "ended" else self.metrics.sequences_expired
        )
        counter.labels(key[1]).inc()

    def _remove(self, key: Key, entry: LiveSequence) -> None:
        del self._live[key]
        self.holdings.remove(key[0], entry.bytes)
        self.metrics.sequences_live.labels(key[1]).dec()

    def _idle(self, entry: LiveSequence, now: float) -> bool:
        return now - entry.last_used >= self.idle_s and not entry.lock.locked()

    def sweep(self) -> int:
        """Expire every sequence idle for ``idle_s``; how many were."""
        now, expired = self.clock(), 0
        for key, entry in list(self._live.items()):
            if now - entry.last_used < self.idle_s:
                break  # ordered by last use: the rest are younger
            if not entry.lock.locked():
                self.forget(key, entry, "expired")
                expired += 1
        return expired

    def lookup(self, key: Key) -> LiveSequence | None:
        entry = self._live.get(key)
        if entry is not None and self._idle(entry, self.clock()):
            self.forget(key, entry, "expired")
            return None
        return entry

    def unknown(self, key: Key) -> SequenceUnknown:
        return SequenceUnknown(key[1], key[2], self._gone.get(key, "never started"))

    def admit(self, key: Key, model: LoadedModel, state: SequenceState) -> LiveSequence:
        caller = key[0]
        size = state_bytes(state)
        if self.holdings.start_refusal(caller, size) is not None:
            self.sweep()  # make room by expiring the idle (a live one is never evicted)
        refusal = self.holdings.start_refusal(caller, size)
        if refusal is not None:
            raise self.refuse(key, refusal)
        entry = LiveSequence(model, state, self.clock(), bytes=size)
        self._live[key] = entry
        self.holdings.add(caller, size)
        self._gone.pop(key, None)
        how = "new" if state.steps == 0 else "resumed"
        self.metrics.sequences_started.labels(key[1], how).inc()
        self.metrics.sequences_live.labels(key[1]).inc()
        return entry

    def refuse(self, key: Key, message: str) -> TooManySequences:
        self.metrics.sequences_refused.labels(key[1]).inc()
        return TooManySequences(
            f"{message}; retry after idle ones expire",
            field="sequence_id",
            retry_after_s=min(self.idle_s, 60.0),
        )

    def grow(self, key: Key, entry: LiveSequence, state: SequenceState) -> None:
        """``entry`` now holds ``state``, if that fits the byte caps (else the refusal)."""
        size = state_bytes(state)
        refusal = self.holdings.growth_refusal(key[0], size, entry.bytes)
        if refusal is not None:
            raise self.refuse(key, refusal)
        self.holdings.grow(key[0], size - entry.bytes)
        entry.bytes = size

    def drop_unstarted(self, key: Key, entry: LiveSequence) -> None:
        """A start whose first keyframes failed never existed: no trace, no tombstone."""
        if self._live.get(key) is entry:
            self._remove(key, entry)
            entry.gone = "never started"

    def touched(self, key: Key, entry: LiveSequence) -> None:
        """``entry`` was just used: the youngest, the last the sweep reaches."""
        entry.last_used = self.clock()
        self._live.move_to_end(key)
