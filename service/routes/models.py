"""``/v1/models``: what is served, and the one admin action, moving an alias.

The listing comes from the registry's snapshot of the store (refreshed every
poll), so it costs no disk access. Promotion goes through ``model_store``
(locked, logged in the alias history) after re-verifying the target, then
refreshes the model at once: when the answer comes back, the new default is
already loaded and warm — or was refused, and ``serving`` says which.
"""

from __future__ import annotations

import logging
import socket
import time
from typing import Annotated

import anyio.to_thread
from fastapi import APIRouter, Path, Query

from model_store import (
    AliasChange,
    AliasError,
    ConflictError,
    IntegrityError,
    InvalidNameError,
    NotFoundError,
    StoreError,
    StoreUnavailableError,
    Tag,
)
from service.assembly import Service
from service.bodies import AliasBody, body_doc
from service.deps import NAME_PATTERN, AdminDep, IsAdminDep, ModelName, StateDep
from service.errors import ApiError, responses
from service.failures import public, version_not_found
from service.registry import ModelRegistry
from service.schemas import (
    AliasChanged,
    AliasHistory,
    AliasHistoryEntry,
    AliasUpdate,
    InputSpecInfo,
    ModelInfo,
    ModelList,
    VersionInfo,
    finite,
    spec_info,
)
from service.served import Served

router = APIRouter(prefix="/v1/models", tags=["models"])
log = logging.getLogger("gnet.service")

AliasName = Annotated[
    str, Path(pattern=NAME_PATTERN, max_length=128, description="Alias to set, e.g. production.")
]


def model_info(registry: ModelRegistry, served: Served) -> ModelInfo:
    loaded = set(served.loaded())
    by_version: dict[int, list[str]] = {}
    for alias, version in served.aliases.items():
        by_version.setdefault(version, []).append(alias)
    versions = [
        VersionInfo(
            version=v,
            family=m.family,
            created_at=m.created_at,
            git_commit=m.git_commit,
            aliases=sorted(by_version.get(v, [])),
            loaded=v in loaded,
            metrics=finite(m.metrics),
            input_spec=spec_info(m),
            classes=dict(m.classes),
        )
        for v, m in sorted(served.manifests.items())
    ]
    default = served.default
    return ModelInfo(
        name=served.name,
        ready=default is not None,
        serving=default.version if default else None,
        aliases=dict(sorted(served.aliases.items())),
        versions=versions,
        input_spec=InputSpecInfo.of(default.spec) if default else None,
        classes=dict(default.classes) if default else None,
        problem=served.problem,
    )


@router.get("", summary="Every served model, its versions, aliases and inputs")
async def list_models(state: StateDep) -> ModelList:
    registry = state.registry
    return ModelList(models=[model_info(registry, s) for _, s in sorted(registry.models.items())])


@router.get(
    "/{name}",
    summary="One model: versions, aliases, metrics, input spec and class names",
    responses=responses(404),
)
async def get_model(name: ModelName, state: StateDep) -> ModelInfo:
    return model_info(state.registry, state.registry.served(name))


async def _history(state: Service, name: str) -> list[AliasChange]:
    """The store's alias history, read at most once per poll interval: on S3 it is a GET
    per change ever made, so a client asking often must not make the store pay each time."""
    cached = state.history_cache.get(name)
    now = time.monotonic()
    if cached is not None and now - cached[0] < state.settings.reload_interval_s:
        return cached[1]
    changes = await anyio.to_thread.run_sync(state.store.history, name)
    state.history_cache[name] = (now, changes)
    return changes


@router.get(
    "/{name}/history",
    summary="Alias changes of a model, a page at a time, oldest first (the store's history)",
    description="By default the newest `limit` changes; `offset` counts from the oldest. "
    "`who` (the writer's host) is shown to the admin token only.",
    responses=responses(404, 503),
)
async def alias_history(
    name: ModelName,
    state: StateDep,
    admin: IsAdminDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Changes per page.")] = 100,
    offset: Annotated[int | None, Query(ge=0, description="First change (0: oldest).")] = None,
) -> AliasHistory:
    state.registry.served(name)  # 404 for a model this service does not serve
    try:
        changes = await _history(state, name)
    except (StoreError, OSError) as error:  # a model gone from the store, a store down
        log.warning("alias history of %s unreadable: %s", name, error)
        raise ApiError(503, "unavailable", f"alias history unreadable ({public(error)})") from error
    start = max(0, len(changes) - limit) if offset is None else offset
    page = [AliasHistoryEntry.model_validate(c.to_dict()) for c in changes[start : start + limit]]
    if not admin:
        page = [entry.model_copy(update={"who": None}) for entry in page]
    return AliasHistory(model=name, total=len(changes), offset=start, changes=page)


@router.put(
    "/{name}/aliases/{alias}",
    summary="Point an alias at a version (admin)",
    description="Requires `Authorization: Bearer <GNET_ADMIN_TOKEN>`; answers 403 while no "
    "token is configured. The version is re-verified first (409 if it fails; 409 too when the "
    "store's alias map cannot be read, or other writers kept moving it). Moving "
    "`production` makes the service load, verify and warm up that version before the "
    "answer; `serving` then names the version answering by default.",
    dependencies=[AdminDep],
    responses=responses(401, 403, 404, 409, 413, 422, 503),
    openapi_extra=body_doc(AliasUpdate),
)
async def set_alias(
    name: ModelName,
    alias: AliasName,
    state: StateDep,
    _: Annotated[None, AdminDep],
    body: AliasBody,
) -> AliasChanged:
    """The token is checked before the body is read: ``AdminDep`` (the route's and this
    parameter's, one call) comes before ``AliasBody``, the body parsed by hand."""
    registry, store = state.registry, state.store
    served = registry.served(name)
    try:
        Tag(name, alias=alias)
    except InvalidNameError as error:
        raise ApiError(422, "invalid_alias", str(error), field="alias") from error
    try:
        if body.version not in served.versions:
            served.versions = await anyio.to_thread.run_sync(store.versions, name)
        if body.version not in served.versions:
            raise version_not_found(name, body.version, served.versions)
        report = await anyio.to_thread.run_sync(store.verify, name, body.version)
    except StoreUnavailableError as error:  # the object store down, or denied
        log.warning("alias %s of %s not set: %s", alias, name, error)
        raise ApiError(503, "unavailable", f"the store cannot be read ({public(error)})") from error
    try:
        report.raise_for_problems()
    except IntegrityError as error:
        raise ApiError(409, "integrity_error", f"not promoted: {error}", field="version") from error
    who = f"gnet-serve@{socket.gethostname()}"
    try:
        change = await anyio.to_thread.run_sync(
            lambda: store.set_alias(name, alias, body.version, who=who)
        )
    except AliasError as error:
        raise ApiError(422, "invalid_alias", str(error), field="alias") from error
    except NotFoundError as error:
        raise ApiError(404, "not_found", str(error), field="version") from error
    except IntegrityError as error:
        # the S3 store moves an alias from what its alias object says: garbled, it cannot
        # move it (the folder store rewrites aliases.json from its history instead)
        raise ApiError(409, "integrity_error", f"alias not set: {error}") from error
    except ConflictError as error:  # other writers kept moving it: nothing was changed
        raise ApiError(409, "conflict", f"alias not set: {error}", field="alias") from error
    except (OSError, StoreUnavailableError) as error:
        # A read-only volume (the container), or an object-store identity that may only
        # read (deploy/k8s serves with one): the write is refused, the service says so.
        log.warning("alias %s of %s not set: %s", alias, name, error)
        raise ApiError(
            503,
            "store_unwritable",
            f"the store {state.settings.store} cannot be written ({public(error)}): "
            "move aliases with `gnet store promote` where the store is writable",
        ) from error
    state.history_cache.pop(name, None)
    await registry.refresh(name)
    default = registry.served(name).default
    return AliasChanged(
        model=name,
        alias=alias,
        version=body.version,
        previous=change.from_,
        serving=default.version if default else None,
    )
