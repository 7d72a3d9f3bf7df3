"""The FastAPI app: routers, error handlers, middleware, and the lifespan that loads models.

Nothing is loaded at import: :func:`create_app` only wires things. The engine
(:class:`~service.assembly.Service`) is built outside the app — by ``gnet
serve``, which shares it with the gRPC server — or, for an app alone, in the
lifespan; starting it starts the watcher, whose first tick loads the default
models in the background. So ``/healthz`` answers from the first
moment, ``/readyz`` once the models are warm, and importing this module costs
no model load (tests and ``gnet --help`` stay fast).
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI

from service.assembly import Service
from service.demo_files import DemoFiles
from service.errors import install_error_handlers
from service.http_entry import HttpEntry
from service.metrics import Metrics
from service.middleware import BodyLimitMiddleware, RequestContextMiddleware
from service.openapi import build_openapi
from service.routes import bench, demo, health, models, predictions, sequences, v2
from service.settings import Settings

DESCRIPTION = """\
Recognition of the current manipulation action and prediction of the next one, from a
window of scene graphs (GNet). Models come from the versioned model store and are
reloaded when an alias moves. Every error answers
`{"error": "<message>", "detail": {"status", "code", "message", "field", "allowed",
"request_id"}}` (`error` is a string, as the v2 protocol requires).
"""


def create_app(settings: Settings | None = None, service: Service | None = None) -> FastAPI:
    """An app over ``service`` (started and stopped by its owner, e.g. ``gnet serve``),
    or a self-contained one for ``settings`` (default: from the environment) whose
    lifespan starts and stops its own :class:`Service`."""
    settings = service.settings if service is not None else settings or Settings()
    metrics = service.metrics if service is not None else Metrics()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        own = service is None
        app.state.gnet = service or Service(settings, metrics)
        if own:
            await app.state.gnet.start()
        try:
            yield
        finally:
            if own:
                await app.state.gnet.stop()

    app = FastAPI(
        title="GNet inference service",
        version="1",
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    install_error_handlers(app)
    for router in (
        health.router,
        models.router,
        predictions.router,
        sequences.router,
        v2.router,
        demo.router,
    ):
        app.include_router(router)
    app.state.demo_files = DemoFiles(settings.demo_examples, settings.demo_images)
    if settings.bench_echo:
        app.include_router(bench.router)
    # Added innermost first: the request context wraps the body limit and the data plane's
    # HTTP entry, so a 401, 413, 431 or 503 has an id; the entry reads the body through
    # the body limit.
    app.add_middleware(
        HttpEntry, max_header_bytes=settings.max_header_bytes, echo=settings.bench_echo
    )
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_body_bytes)
    app.add_middleware(RequestContextMiddleware, metrics=metrics)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build_openapi(app)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
