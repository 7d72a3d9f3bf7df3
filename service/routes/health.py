"""``/healthz`` (the process answers), ``/readyz`` (it can serve), ``/metrics``.

Liveness never looks at models: a process that is loading, or that refused a
corrupted version, is alive and must not be restarted for it. Readiness is
true once every default model is loaded and its warm-up prediction passed.
"""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST
from pydantic import BaseModel

from service.deps import StateDep
from service.errors import ApiError, responses

router = APIRouter(tags=["health"])


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    status: str
    models: dict[str, int | None]


@router.get("/healthz", summary="Liveness: the process answers")
async def healthz() -> Health:
    return Health(status="alive")


@router.get(
    "/readyz",
    summary="Readiness: the default models are loaded and warm",
    responses=responses(503),
)
async def readyz(state: StateDep) -> Readiness:
    registry = state.registry
    serving = {
        name: (s.default.version if s.default else None) for name, s in registry.models.items()
    }
    if not registry.ready:
        missing = [n for n in (state.settings.models or serving) if serving.get(n) is None]
        if not registry.initialised:
            detail = "loading the default models"
        elif missing:
            detail = f"not loaded (yet): {', '.join(missing)}"
        else:
            detail = f"no model to serve in store {state.settings.store}"
        raise ApiError(503, "not_ready", detail, headers={"Retry-After": "1"})
    return Readiness(status="ready", models=serving)


@router.get(
    "/metrics",
    summary="Prometheus metrics",
    response_class=Response,
    responses={200: {"content": {CONTENT_TYPE_LATEST.split(";")[0]: {}}}},
)
async def metrics(state: StateDep) -> Response:
    return Response(state.metrics.exposition(), media_type=CONTENT_TYPE_LATEST)
