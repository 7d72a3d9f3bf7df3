"""One error shape for every failure, whoever raises it.

Every non-2xx answer is ``{"error": "<message>", "detail": {"status", "code",
"message", "field", "allowed", "request_id"}}``. ``error`` is a plain string
because the Open Inference Protocol (KServe v2) defines it so and Triton's
client fails on anything else; the structure lives in ``detail``. Our own
:class:`ApiError`, FastAPI's request
validation, Starlette's 404/405, the body limit's 413, a featurization error
from ``scene_graph`` and the transport-free errors of :mod:`service.failures`
(mapped here, once, by :data:`HTTP_STATUS`) all go through :func:`error_response`,
so a client needs one parser. An unexpected exception still answers in that
shape (500), after being logged with its traceback.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException
from starlette.routing import Match

from scene_graph import FeaturizationError
from service.failures import (
    InvalidInput,
    NonFiniteOutput,
    NotFound,
    QuotaExceeded,
    SequenceUnknown,
    ServiceError,
    Unauthenticated,
    Unavailable,
)
from service.fields import field_from_loc, message_of
from service.logs import current_request_id

log = logging.getLogger("gnet.service")

_CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "body_too_large",
    415: "unsupported_media_type",
    422: "invalid_request",
    429: "too_many_requests",
    500: "internal_error",
    503: "unavailable",
}


class ErrorDetail(BaseModel):
    status: int
    code: str
    message: str
    field: str | None = None
    allowed: list[str] | None = None
    request_id: str | None = None


class ErrorBody(BaseModel):
    """The body of every error response."""

    error: str = Field(description="The message (a string, as the v2 protocol requires).")
    detail: ErrorDetail


class ApiError(Exception):
    """An answer other than 2xx, raised anywhere below a route."""

    def __init__(
        self,
        status: int,
        code: str,
        message: str,
        *,
        field: str | None = None,
        allowed: Sequence[str] | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message
        self.field = field
        self.allowed = list(allowed) if allowed is not None else None
        self.headers = dict(headers or {})


# The one mapping of the domain errors (service/failures.py) to HTTP statuses.
HTTP_STATUS: dict[type[ServiceError], int] = {
    NotFound: 404,
    InvalidInput: 422,
    SequenceUnknown: 409,
    QuotaExceeded: 429,
    Unauthenticated: 401,
    Unavailable: 503,
    NonFiniteOutput: 422,
}


def http_status(error: ServiceError) -> int:
    for kind in type(error).__mro__:
        if kind in HTTP_STATUS:
            return HTTP_STATUS[kind]
    return 500


def as_api_error(error: ServiceError) -> ApiError:
    """A domain error in HTTP's terms: its status, and Retry-After when it says when."""
    headers = {}
    if error.retry_after_s is not None:
        headers["Retry-After"] = str(max(1, round(error.retry_after_s)))
    return ApiError(
        http_status(error),
        error.code,
        error.message,
        field=error.field,
        allowed=error.allowed,
        headers=headers,
    )


def api_error_of(error: Exception) -> ApiError | None:
    """Any failure a route may see, as the one HTTP error (None: an unexpected one, which
    is logged and answered 500 on every path)."""
    if isinstance(error, ApiError):
        return error
    if isinstance(error, ServiceError):
        return as_api_error(error)
    if isinstance(error, FeaturizationError):
        return ApiError(
            422, "invalid_graph", error.message, field=error.field, allowed=error.allowed
        )
    # Not a pydantic ValidationError: a client's body, message or token is validated where
    # it is parsed, and refused there as InvalidInput; one raised anywhere else is the
    # server's own data failing its schema, a bug answered 500 and logged.
    return None


def error_body(error: ApiError) -> dict[str, Any]:
    """The one error shape as a JSON-ready dict (a WebSocket message sends it as is)."""
    detail = ErrorDetail(
        status=error.status,
        code=error.code,
        message=error.message,
        field=error.field,
        allowed=error.allowed,
        request_id=current_request_id(),
    )
    return ErrorBody(error=error.message, detail=detail).model_dump(mode="json")


class BodyTooLarge(HTTPException):
    """Raised while the body streams in; an ``HTTPException`` so FastAPI passes it on."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body exceeds the limit GNET_MAX_BODY_BYTES = {limit} bytes")


def error_response(error: ApiError) -> JSONResponse:
    return JSONResponse(error_body(error), status_code=error.status, headers=error.headers)


_SUBFIELD = re.compile(r"^(edges\[\d+\](?:\.(?:source|target))?)")


def _validation_error(exc: RequestValidationError) -> ApiError:
    errors = exc.errors()
    first: dict[str, Any] = dict(errors[0]) if errors else {"loc": ("body",), "msg": "invalid"}
    field = field_from_loc(first.get("loc", ("body",)))
    message = message_of(first)
    # The schema's keyframe checks report at the keyframe; point at the edge or the nodes.
    if (sub := _SUBFIELD.match(message)) is not None:
        field = f"{field}.{sub.group(1)}"
    elif message.startswith("duplicate node id"):
        field = f"{field}.nodes"
    if first.get("type") == "json_invalid":
        context = first.get("ctx") or {}
        field, message = "body", f"body is not valid JSON: {context.get('error', message)}"
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
    return ApiError(422, "invalid_request", message, field=field)


def http_error_of(error: Exception) -> ApiError | None:
    """:func:`api_error_of`, and a body's validation as FastAPI's handler words it: what
    the data plane's HTTP entry answers for anything a route's handlers would."""
    if isinstance(error, RequestValidationError):
        return _validation_error(error)
    return api_error_of(error)


async def _on_api_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ApiError)
    return error_response(exc)


async def _on_service_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ServiceError)
    return error_response(as_api_error(exc))


async def _on_validation(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    return error_response(_validation_error(exc))


async def _on_http(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, HTTPException)
    code = _CODES.get(exc.status_code, "error")
    message = exc.detail if isinstance(exc.detail, str) else code.replace("_", " ")
    if exc.status_code == 404 and message == "Not Found":
        message = f"no route {request.url.path}"
    elif exc.status_code == 405 and message == "Method Not Allowed":
        message = f"method {request.method} not allowed on {request.url.path}"
    headers = dict(exc.headers or {})
    if exc.status_code == 405:  # every route of the path, not only the first (POST + DELETE)
        headers["Allow"] = ", ".join(_allowed_methods(request))
    if exc.status_code == 400 and message == "There was an error parsing the body":
        # FastAPI's answer to a body it cannot decode (e.g. not UTF-8): as bad JSON is.
        return error_response(
            ApiError(422, "invalid_request", "body is not valid UTF-8 JSON", field="body")
        )
    field = "body" if exc.status_code == 413 else None
    return error_response(ApiError(exc.status_code, code, message, field=field, headers=headers))


def _allowed_methods(request: Request) -> list[str]:
    methods: set[str] = set()
    for route in request.app.router.routes:
        match, _ = route.matches(request.scope)
        if match != Match.NONE:
            methods |= set(getattr(route, "methods", None) or ())
    return sorted(methods)


async def _on_featurization(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, FeaturizationError)
    api = api_error_of(exc)
    assert api is not None
    return error_response(api)


async def _on_unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
    return error_response(ApiError(500, "internal_error", "internal error; see the server log"))


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ApiError, _on_api_error)
    app.add_exception_handler(ServiceError, _on_service_error)
    app.add_exception_handler(RequestValidationError, _on_validation)
    app.add_exception_handler(HTTPException, _on_http)
    app.add_exception_handler(FeaturizationError, _on_featurization)
    app.add_exception_handler(Exception, _on_unexpected)


def responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries documenting the error shape for these statuses."""
    return {
        status: {"model": ErrorBody, "description": _CODES.get(status, "error").replace("_", " ")}
        for status in statuses
    }
