"""``Annotated`` dependencies the routes declare: app state, the model asked for, admin.

Everything a route needs arrives through these, never through globals, so an
app built by :func:`service.app.create_app` is self-contained (tests build
several in one process).
"""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, Path, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.assembly import Service
from service.bodies import MODEL_SCOPE_KEY
from service.dataplane.callers import KEY_HEADER
from service.dataplane.recording import note_model
from service.errors import ApiError
from service.runtime import LoadedModel

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]*$"


AppState = Service  # what every request shares (service/assembly.py)


async def get_state(request: Request) -> AppState:
    # async on purpose: FastAPI runs a plain ``def`` dependency in its thread pool, a
    # thread handoff per request for one attribute read (benchmarks/README.md).
    state: AppState = request.app.state.gnet
    return state


StateDep = Annotated[AppState, Depends(get_state)]

ModelName = Annotated[
    str, Path(pattern=NAME_PATTERN, max_length=128, description="Model name, e.g. maniac.")
]
VersionQuery = Annotated[
    int | None, Query(ge=1, le=2**31 - 1, description="A version number (not with alias).")
]
AliasQuery = Annotated[
    str | None,
    Query(
        pattern=NAME_PATTERN,
        max_length=128,
        description="An alias, or latest. Default: production if set, else latest.",
    ),
]


async def caller_of(request: Request, state: StateDep) -> str:
    """The caller's name (its API key's client, else its peer address): 401 when keys are
    on and none or a bad one came. Declared before the body, so that 401 comes first."""
    peer = request.client.host if request.client else None
    return state.callers.identify(request.headers.getlist(KEY_HEADER), peer)


CallerDep = Annotated[str, Depends(caller_of)]


async def selected_model(
    request: Request,
    state: StateDep,
    name: ModelName,
    _: CallerDep,
    version: VersionQuery = None,
    alias: AliasQuery = None,
) -> LoadedModel:
    """Resolve ``?version=`` / ``?alias=`` to a loaded version, held for the request —
    only once the caller is known: an unauthenticated request loads and looks up nothing.
    Kept in the scope, where the body's count before parsing reads its family's costs."""
    model = await state.registry.get(name, version, alias)
    note_model(model.name, model.version)
    request.scope[MODEL_SCOPE_KEY] = model
    return model


ModelDep = Annotated[LoadedModel, Depends(selected_model)]

_bearer = HTTPBearer(
    auto_error=False, description="The admin token (GNET_ADMIN_TOKEN) as a bearer token."
)


async def require_admin(
    state: StateDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """403 when no token is configured, 401 when the caller's is missing or wrong."""
    token = state.settings.admin_token
    if token is None:
        raise ApiError(
            403, "admin_disabled", "admin endpoints are disabled: GNET_ADMIN_TOKEN is not set"
        )
    challenge = {"WWW-Authenticate": "Bearer"}
    if credentials is None:
        raise ApiError(
            401, "unauthorized", "Authorization: Bearer <token> is required", headers=challenge
        )
    given = credentials.credentials.encode("utf-8", "surrogateescape")
    if not hmac.compare_digest(given, token.get_secret_value().encode()):
        raise ApiError(401, "unauthorized", "invalid admin token", headers=challenge)


AdminDep = Depends(require_admin)


async def is_admin(
    state: StateDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> bool:
    """Whether the caller sent the admin token (what only an admin may see is shown)."""
    token = state.settings.admin_token
    if token is None or credentials is None:
        return False
    given = credentials.credentials.encode("utf-8", "surrogateescape")
    return hmac.compare_digest(given, token.get_secret_value().encode())


IsAdminDep = Annotated[bool, Depends(is_admin)]
