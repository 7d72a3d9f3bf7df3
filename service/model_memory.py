"""What loaded model versions hold in memory, and the budget they share.

A chain version held ~130 MB once loaded, and a version pinned by a live
sequence stayed in memory after the registry's LRU had let it go: RSS reached
2,111 MB while five versions were listed (issue 27). Here each version's
footprint is measured as it loads (the process's resident memory before and
after, loads taken one at a time; at least its ONNX files' size), and the
versions the registry holds — defaults, others, and those live sequences run
on, which it never lets go — share ``GNET_MODEL_MEMORY_MB``:

* before a version is loaded on request, unpinned versions other than the
  defaults are let go, least recently used first, until it fits; if it still
  does not (the rest are defaults or run live sequences), the request is a
  :class:`~service.failures.QuotaExceeded` (429, ``Retry-After``) naming the
  setting — never an eviction of a live sequence's version;
* a new default (the hot reload) always loads: it replaces one.

Every version counts at the largest footprint measured of its model (a later
load may reuse memory freed earlier and measure less); before the first load
of a model, its estimate is the version's files' size.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import TypeVar

from model_store import Manifest
from service.failures import QuotaExceeded

T = TypeVar("T")
MB = 2**20
RETRY_AFTER_S = 5.0


def resident_bytes() -> int:
    """This process's resident memory (Linux ``/proc``; 0 where unknown)."""
    try:
        with open("/proc/self/statm") as statm:
            return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def files_bytes(manifest: Manifest | None) -> int:
    if manifest is None:
        return 0
    return sum(int(getattr(entry, "size", 0) or 0) for entry in manifest.files.values())


class ModelMemory:
    """Footprints of loaded versions and the budget they share (module docstring)."""

    def __init__(self, budget_mb: float) -> None:
        self.budget = int(budget_mb * MB)
        self.budget_mb = budget_mb
        self.footprints: dict[tuple[str, int], int] = {}
        self._measuring = threading.Lock()

    def measured(self, key: tuple[str, int], manifest: Manifest | None, load: Callable[[], T]) -> T:
        """``load()`` (in a worker thread), its footprint recorded under ``key``."""
        with self._measuring:  # one load at a time, or their growths mix
            before = resident_bytes()
            loaded = load()
            grown = resident_bytes() - before
        self.footprints[key] = max(grown, files_bytes(manifest))
        return loaded

    def _largest(self, name: str) -> int:
        return max((b for (n, _), b in self.footprints.items() if n == name), default=0)

    def estimate(self, key: tuple[str, int], manifest: Manifest | None) -> int:
        return self._largest(key[0]) or files_bytes(manifest)

    def held(self, keys: set[tuple[str, int]]) -> int:
        """What ``keys`` hold, each version counted at its model's largest footprint (a
        later load of the same model may reuse freed memory and measure less)."""
        return sum(self._largest(name) for name, _ in keys)

    def refusal(self, name: str, version: int, needed: int, held: int) -> QuotaExceeded:
        return QuotaExceeded(
            f"loading {name}:{version} (~{needed / MB:.0f} MB) would pass the limit "
            f"GNET_MODEL_MEMORY_MB = {self.budget_mb:g} of loaded model versions "
            f"({held / MB:.0f} MB held by versions that serve by default or run live "
            "sequences); retry once sequences end",
            code="model_memory_exceeded",
            field="version",
            retry_after_s=RETRY_AFTER_S,
        )
