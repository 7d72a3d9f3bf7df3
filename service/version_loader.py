"""Loading one model version: verified, opened, warmed up, measured; or refused and why.

The registry (:mod:`service.registry`) decides what to load; this does it, in a
worker thread, one lock per version (so two requests for it load it once),
its footprint measured for ``GNET_MODEL_MEMORY_MB`` (:mod:`service.model_memory`).
A failure is logged with its text, counted in ``/metrics`` and remembered with
its kind only (what clients hear), and not retried before ``GNET_RELOAD_RETRY_S``.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import time

import anyio.to_thread

from model_store import Store
from service.failures import public
from service.metrics import Metrics
from service.model_memory import ModelMemory
from service.runtime import LoadedModel, load_model
from service.served import Served
from service.settings import Settings

log = logging.getLogger("gnet.registry")


class VersionLoader:
    def __init__(
        self, store: Store, settings: Settings, metrics: Metrics, memory: ModelMemory
    ) -> None:
        self.store = store
        self.settings = settings
        self.metrics = metrics
        self.memory = memory
        self._locks: dict[tuple[str, int], asyncio.Lock] = {}

    def loading(self) -> set[tuple[str, int]]:
        """The versions being loaded now."""
        return {key for key, lock in list(self._locks.items()) if lock.locked()}

    async def load(self, served: Served, version: int) -> LoadedModel | None:
        """Load one version, or record why not; None if it failed (now or recently)."""
        failed = served.failed.get(version)
        if failed is not None and time.monotonic() - failed[0] < self.settings.reload_retry_s:
            return None
        lock = self._locks.setdefault((served.name, version), asyncio.Lock())
        async with lock:
            for model in (served.default, served.others.get(version)):
                if model is not None and model.version == version:
                    return model
            labels = {"model": served.name, "version": str(version)}
            started = time.perf_counter()
            try:
                model = await anyio.to_thread.run_sync(
                    self.memory.measured,
                    (served.name, version),
                    served.manifests.get(version),
                    functools.partial(
                        load_model,
                        self.store,
                        served.name,
                        version,
                        self.settings.ort_threads,
                        self.settings.ort_chunk,
                    ),
                )
            except Exception as error:  # any failure means "do not serve it"
                reason = type(error).__name__
                # What clients hear is the kind only; the text (paths, keys) is logged here.
                served.failed[version] = (time.monotonic(), public(error))
                self.metrics.model_loads.labels(outcome="failed", **labels).inc()
                self.metrics.model_load_failures.labels(reason=reason, **labels).inc()
                log.error(
                    "refusing %s:%s: %s",
                    served.name,
                    version,
                    error,
                    extra={"fields": {**labels, "reason": reason}},
                )
                return None
            seconds = time.perf_counter() - started
            served.failed.pop(version, None)
            self.metrics.model_loads.labels(outcome="loaded", **labels).inc()
            self.metrics.load_seconds.labels(served.name).observe(seconds)
            footprint = self.memory.footprints.get((served.name, version), 0) / 2**20
            log.info(
                "loaded %s:%s in %.2f s (%.0f MB)",
                served.name,
                version,
                seconds,
                footprint,
                extra={
                    "fields": {
                        **labels,
                        "seconds": round(seconds, 3),
                        "footprint_mb": round(footprint, 1),
                    }
                },
            )
            return model
