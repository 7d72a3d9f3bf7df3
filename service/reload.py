"""The hot-reload watcher: a background task that polls the store.

Polling (every ``reload_interval_s``) rather than inotify keeps it portable
and makes it see every way an alias can move — this service's own endpoint,
``gnet store promote`` from a shell, a publisher in another container on a
shared volume. A tick costs a directory listing and one small JSON read per
model; the expensive part (verify, open, warm up) only runs when a default
actually moved. The first tick is the initial load, so ``/healthz`` answers
while models load and ``/readyz`` turns ready when they are warm.
"""

from __future__ import annotations

import asyncio
import logging

from service.registry import ModelRegistry

log = logging.getLogger("gnet.reload")


async def watch_store(registry: ModelRegistry, interval_s: float) -> None:
    """Refresh forever; an unexpected error is logged and the next tick tries again."""
    while True:
        try:
            await registry.refresh_all()
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("store refresh failed; retrying in %.1f s", interval_s)
        await asyncio.sleep(interval_s)
