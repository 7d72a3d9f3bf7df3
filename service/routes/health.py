"""``/healthz`` (the process answers), ``/readyz`` (it can serve), ``/metrics``.

Liveness never looks at models: a process that is loading, or that refused a
corrupted version, is alive and must not be restarted for it. Readiness is
true once every default model is loaded and its warm-up prediction passed.
"""

from __future__ import annotations

import hmac

import anyio.to_thread
from fastapi import APIRouter, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST
from pydantic import BaseModel, Field

from model_store import Store, StoreError
from service.deps import StateDep, caller_of
from service.errors import ApiError, responses
from service.registry import ModelRegistry

router = APIRouter(tags=["health"])


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    status: str
    models: dict[str, int | None]
    store: str = Field(
        description="'ok', or why the object store cannot be read and the cache answers."
    )
    unready: dict[str, str] = Field(
        default_factory=dict,
        description="Models this replica should serve but cannot (yet), and why: one bad "
        "model of several does not take the replica out (GNET_REQUIRED_MODELS does).",
    )
    degraded: dict[str, str] = Field(
        default_factory=dict,
        description="Models served, but not as the store says, and why (e.g. an unreadable "
        "aliases.json: the aliases last read, else those the store's history replays to, "
        "else the latest verified version, answer; the text says which).",
    )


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
    for name in registry.wanted():
        serving.setdefault(name, None)
    offline = state.store.offline  # a caching store whose object store is down says why
    store = f"unavailable, serving from the cache: {offline}" if offline else "ok"
    if not registry.ready:
        missing = [n for n in registry.wanted() if serving.get(n) is None]
        if not registry.initialised:
            detail = "loading the default models"
        elif missing:
            detail = f"not loaded (yet): {', '.join(_why(registry, n) for n in missing)}"
        elif not await _store_exists(state.store):
            detail = f"store {state.store.url} does not exist (or cannot be reached)"
        elif problem := registry.store_problems().get("*"):
            detail = f"cannot list the models of store {state.store.url}: {problem}"
        else:
            detail = f"no model to serve in store {state.store.url}"
        if offline:
            detail += f"; object store unavailable: {offline}"
        raise ApiError(503, "not_ready", detail, headers={"Retry-After": "1"})
    unready = {n: _why(registry, n) for n in registry.wanted() if serving.get(n) is None}
    degraded = {n: s.problem for n, s in registry.models.items() if s.problem}
    return Readiness(
        status="ready", models=serving, store=store, unready=unready, degraded=degraded
    )


def _why(registry: ModelRegistry, name: str) -> str:
    """``maniac``, with the version refused and why, or the store's complaint, if any."""
    served = registry.models.get(name)
    refused = served.refusal() if served else None
    problem = registry.store_problems().get(name)
    reasons = [r for r in (refused, f"store: {problem}" if problem else None) if r]  # kinds only
    return f"{name} ({'; '.join(reasons)})" if reasons else name


async def _store_exists(store: Store) -> bool:
    try:
        return bool(await anyio.to_thread.run_sync(store.exists))
    except StoreError:
        return False


@router.get(
    "/metrics",
    summary="Prometheus metrics (with API keys: a valid X-API-Key or the admin token)",
    response_class=Response,
    responses={200: {"content": {CONTENT_TYPE_LATEST.split(";")[0]: {}}}, **responses(401)},
)
async def metrics(request: Request, state: StateDep) -> Response:
    """With API keys on, only for a caller with a valid key or the admin token: what it
    shows (live sequences, loads, refusals) is not for anyone who can reach the port.
    (Read by hand, not declared: without keys the route stays open, and says so.)"""
    if state.callers.keys is not None and not _sent_admin_token(request, state):
        await caller_of(request, state)  # 401 without a valid key
    return Response(state.metrics.exposition(), media_type=CONTENT_TYPE_LATEST)


def _sent_admin_token(request: Request, state: StateDep) -> bool:
    token = state.settings.admin_token
    scheme, _, given = request.headers.get("authorization", "").partition(" ")
    if token is None or scheme.lower() != "bearer":
        return False
    sent = given.strip().encode("utf-8", "surrogateescape")
    return hmac.compare_digest(sent, token.get_secret_value().encode())
