"""What the live sequences hold, per caller and all together, against their caps.

The engine (:mod:`service.sequences.engine`) keeps the table; this keeps the
counts that the caps are checked against, so that a check is a dictionary
look-up and never a walk over the table: live sequences (``GNET_MAX_SEQUENCES``
all together, ``GNET_CALLER_MAX_SEQUENCES`` a caller) and their estimated bytes
(``GNET_SEQUENCE_MEMORY_MB`` all together, ``GNET_CALLER_SEQUENCE_MEMORY_MB`` a
caller, ``GNET_MAX_SEQUENCE_BYTES`` one sequence). A caller's own quotas come
from :class:`~service.dataplane.callers.Callers` (its key may override them).

A cap that is reached is said as a reason (the engine answers 429 with it:
retry when some expire); one sequence too large for any cap is a
:class:`~service.failures.LimitExceeded` (422: no wait will make it fit).
"""

from __future__ import annotations

from service.dataplane.callers import Callers
from service.failures import LimitExceeded

MB = 2**20


class Holdings:
    def __init__(
        self, callers: Callers, *, max_sequences: int, max_sequence_bytes: int, memory_bytes: int
    ) -> None:
        self.callers = callers
        self.max_sequences = max_sequences
        self.max_sequence_bytes = max_sequence_bytes
        self.memory_bytes = memory_bytes
        self.sequences = 0
        self.bytes = 0
        self._sequences: dict[str, int] = {}
        self._bytes: dict[str, int] = {}

    def of(self, caller: str) -> tuple[int, int]:
        """The caller's live sequences and their bytes."""
        return self._sequences.get(caller, 0), self._bytes.get(caller, 0)

    # -- checks ----------------------------------------------------------------

    def start_refusal(self, caller: str, size: int) -> str | None:
        """Why one more sequence of ``size`` bytes may not start now (None: it may)."""
        quota = self.callers.quotas(caller).max_sequences
        mine, _ = self.of(caller)
        if self.sequences >= self.max_sequences:
            return (
                f"the server holds as many live sequences as it may: the limit "
                f"GNET_MAX_SEQUENCES = {self.max_sequences} is reached"
            )
        if mine >= quota:
            return (
                f"caller {caller} has {mine} live sequences: its quota "
                f"GNET_CALLER_MAX_SEQUENCES = {quota} is reached"
            )
        return self.growth_refusal(caller, size, 0)

    def growth_refusal(self, caller: str, size: int, held: int) -> str | None:
        """Why a sequence of ``held`` bytes may not become ``size`` bytes (None: it may);
        :class:`LimitExceeded` when no sequence may ever be that large."""
        if size > self.max_sequence_bytes:
            raise LimitExceeded(
                f"the sequence would hold ~{size} bytes, over the limit "
                f"GNET_MAX_SEQUENCE_BYTES = {self.max_sequence_bytes}: send smaller keyframes; "
                "the sequence is unchanged",
                field="keyframes",
            )
        _, mine = self.of(caller)
        quota = self.callers.quotas(caller).sequence_memory_mb
        if mine - held + size > quota * MB:
            return (
                f"caller {caller}'s live sequences hold ~{mine} bytes: its quota "
                f"GNET_CALLER_SEQUENCE_MEMORY_MB = {quota:g} is reached"
            )
        if self.bytes - held + size > self.memory_bytes:
            return (
                f"the server's live sequences hold as much as they may: the limit "
                f"GNET_SEQUENCE_MEMORY_MB = {self.memory_bytes / MB:g} is reached (yours: "
                f"~{mine} bytes)"
            )
        return None

    # -- changes ---------------------------------------------------------------

    def add(self, caller: str, size: int) -> None:
        self.sequences += 1
        self._sequences[caller] = self._sequences.get(caller, 0) + 1
        self.grow(caller, size)

    def grow(self, caller: str, change: int) -> None:
        self.bytes += change
        self._bytes[caller] = self._bytes.get(caller, 0) + change

    def remove(self, caller: str, size: int) -> None:
        self.sequences -= 1
        self.bytes -= size
        left = self._sequences[caller] - 1
        if left:
            self._sequences[caller] = left
            self._bytes[caller] -= size
        else:  # forget the caller: peer-address callers come and go
            del self._sequences[caller]
            self._bytes.pop(caller, None)
