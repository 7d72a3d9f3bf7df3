"""The FastAPI app: routers, error handlers, middleware, and the lifespan that loads models.

Nothing is loaded at import: :func:`create_app` only wires things, and the
lifespan opens the store and starts the watcher, whose first tick loads the
default models in the background. So ``/healthz`` answers from the first
moment, ``/readyz`` once the models are warm, and importing this module costs
no model load (tests and ``gnet --help`` stay fast).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import anyio.to_thread
from fastapi import FastAPI

from model_store import Store, StoreError, open_store
from service.batching import MicroBatcher
from service.cache import CachingStore
from service.demo_files import DemoFiles
from service.deps import AppState
from service.errors import install_error_handlers
from service.metrics import Metrics
from service.middleware import BodyLimitMiddleware, RequestContextMiddleware
from service.openapi import build_openapi
from service.registry import ModelRegistry
from service.reload import watch_store
from service.routes import bench, demo, health, models, predictions, v2
from service.settings import Settings

log = logging.getLogger("gnet.service")

DESCRIPTION = """\
Recognition of the current manipulation action and prediction of the next one, from a
window of scene graphs (GNet). Models come from the versioned model store and are
reloaded when an alias moves. Every error answers
`{"error": "<message>", "detail": {"status", "code", "message", "field", "allowed",
"request_id"}}` (`error` is a string, as the v2 protocol requires).
"""


def warn_if_missing(store: Store) -> None:
    """A store folder or bucket that does not exist is a typo more often than not: say so."""
    try:
        if not store.exists():
            log.warning("store %s does not exist: nothing to serve until it does", store.url)
    except StoreError as error:
        log.warning("store %s cannot be reached: %s", store.url, error)


def create_app(settings: Settings | None = None) -> FastAPI:
    """A self-contained app for ``settings`` (default: from the environment)."""
    settings = settings or Settings()
    metrics = Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = open_store(settings.store)
        await anyio.to_thread.run_sync(warn_if_missing, store)
        if settings.cache_dir is not None:
            store = CachingStore(store, settings.cache_dir)
        registry = ModelRegistry(store, settings, metrics)
        batcher = None
        if settings.micro_batch:
            batcher = MicroBatcher(settings.micro_batch_max, settings.micro_batch_wait_ms / 1000)
        app.state.gnet = AppState(settings, store, registry, metrics, batcher)
        watcher = asyncio.create_task(watch_store(registry, settings.reload_interval_s))
        try:
            yield
        finally:
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
            if batcher is not None:
                batcher.close()

    app = FastAPI(
        title="GNet inference service",
        version="1",
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    install_error_handlers(app)
    for router in (health.router, models.router, predictions.router, v2.router, demo.router):
        app.include_router(router)
    app.state.demo_files = DemoFiles(settings.demo_examples, settings.demo_images)
    if settings.bench_echo:
        app.include_router(bench.router)
    # Added innermost first: the request context wraps the body limit, so a 413 has an id.
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_body_bytes)
    app.add_middleware(RequestContextMiddleware, metrics=metrics)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build_openapi(app)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
