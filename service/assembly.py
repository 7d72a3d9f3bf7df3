"""The service's engine, assembled once, outside any transport.

:class:`Service` holds what every transport shares — settings, store,
registry, metrics, the micro-batcher, the sequence engine — and runs the
background tasks (the store watcher, the idle-sequence sweep). ``gnet serve``
builds one and hands it to both the FastAPI app and the gRPC server; an app
built alone (tests) builds its own in its lifespan. Nothing here imports a
web framework.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

import anyio.to_thread

from model_store import AliasChange, Store, StoreError, open_store
from service.batching import MicroBatcher
from service.dataplane.admission import Admission, admitted_caller, turn_lent
from service.dataplane.callers import Callers
from service.dataplane.entry import DataPlane
from service.dataplane.limits import RequestLimits
from service.metrics import Metrics
from service.registry import ModelRegistry
from service.reload import watch_store
from service.sequences.engine import SequenceEngine
from service.sequences.tokens import StateTokens, new_key
from service.settings import Settings

log = logging.getLogger("gnet.service")


def warn_if_missing(store: Store) -> None:
    """A store folder or bucket that does not exist is a typo more often than not: say so."""
    try:
        if not store.exists():
            log.warning("store %s does not exist: nothing to serve until it does", store.url)
    except StoreError as error:
        log.warning("store %s cannot be reached: %s", store.url, error)


def state_tokens(settings: Settings) -> StateTokens:
    """The tokens under ``GNET_SEQUENCE_KEY`` (the first key issues), or a random key."""
    keys = [k.get_secret_value().encode() for k in settings.sequence_key]
    if not keys:
        log.warning(
            "GNET_SEQUENCE_KEY is not set: state tokens are valid on this process only, so "
            "replicas cannot resume each other's sequences (set one shared key on every replica)"
        )
    return StateTokens(
        keys or [new_key()],
        ttl_s=settings.sequence_token_ttl_s,
        max_token_bytes=settings.state_token_limit,
        max_document_bytes=settings.max_sequence_bytes,
    )


class Service:
    """Everything a request may touch, for one process (see the module docstring)."""

    def __init__(self, settings: Settings, metrics: Metrics | None = None) -> None:
        self.settings = settings
        self.metrics = metrics or Metrics()
        # a folder, or s3://bucket/prefix; with GNET_CACHE_DIR read through a verified cache,
        # which never evicts what this process serves, loads, or runs a sequence on
        self.store: Store = open_store(
            settings.store,
            cache_dir=settings.cache_dir,
            cache_max_mb=settings.cache_max_mb,
            pinned=self.pinned_versions,
        )
        self.registry = ModelRegistry(self.store, settings, self.metrics)
        self.batcher = MicroBatcher(
            settings.micro_batch_max,
            settings.micro_batch_wait_ms / 1000,
            settings.micro_batch,
            max_queue=settings.micro_batch_queue,
            model_calls=self.metrics.model_calls,
            admitted=admitted_caller,
            waiting=turn_lent,
        )
        self.limits = RequestLimits.of(settings)
        self.admission = Admission(
            settings.max_inflight, settings.caller_max_inflight, settings.running_requests
        )
        self.callers = Callers(settings)
        self.sequences = SequenceEngine(
            self.registry,
            self.batcher,
            self.metrics,
            tokens=state_tokens(settings),
            callers=self.callers,
            idle_s=settings.sequence_idle_s,
            max_sequences=settings.max_sequences,
            max_keyframes=settings.max_keyframes,
            max_sequence_bytes=settings.max_sequence_bytes,
            memory_bytes=int(settings.sequence_memory_mb * 2**20),
            lend_turn=turn_lent,
        )
        self.registry.sequence_pins = self.sequences.versions  # the memory budget counts them
        # the model work every transport hands over
        self.dataplane = DataPlane(self.registry, self.limits, self.batcher)
        self.history_cache: dict[str, tuple[float, list[AliasChange]]] = {}  # routes/models.py
        self._tasks: list[asyncio.Task[None]] = []

    def pinned_versions(self) -> set[tuple[str, int]]:
        """What the cache must keep: the versions served, being loaded, or running a sequence.

        Called from the cache's thread: both reads copy what they iterate.
        """
        return self.registry.pinned_versions() | self.sequences.versions()

    async def start(self) -> None:
        """Start the watcher (whose first tick loads the models) and the sweep."""
        if self._tasks:
            return
        await anyio.to_thread.run_sync(warn_if_missing, self.store)
        sweep_every = min(5.0, self.settings.sequence_idle_s / 4)
        self._tasks = [
            asyncio.create_task(watch_store(self.registry, self.settings.reload_interval_s)),
            asyncio.create_task(self.sequences.sweep_forever(sweep_every)),
        ]

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks = []
        self.batcher.close()
