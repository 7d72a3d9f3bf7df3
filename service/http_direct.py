"""The model-work routes answered straight from the data plane, without FastAPI's routing.

Profiled at c = 8 (``benchmarks/results/profile-*.json``), FastAPI's routing,
dependency resolution and response handling were a large share of a v2 infer's
and a ``/predict``'s server time, for work the HTTP entry had already done
(identify, admit, read the body). So :func:`direct_route` recognises the model
work it can answer — ``/v1/models/{name}/predict``, ``/predict/batch``, the bench
``echo``, a REST sequence step (``POST /v1/models/{name}/sequences/{id}``), and v2
``infer`` with or without ``/versions/{v}`` — and :func:`answer`
decodes the body, hands it to :class:`~service.dataplane.entry.DataPlane`, and
encodes the answer, each error through the one HTTP mapping
(:func:`service.errors.http_error_of`). Anything unusual in the path or query (a
name or version FastAPI would refuse, an unknown query parameter, a repeated one)
is not recognised and goes to the FastAPI route, which answers it exactly as
before; those routes run the same data-plane calls, and the OpenAPI document
still describes them.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass
from urllib.parse import parse_qsl

import anyio.to_thread
from starlette.responses import Response
from starlette.types import Receive, Scope, Send

from scene_graph import Sequence
from service import oip, v2
from service.assembly import Service
from service.bodies import MODEL_SCOPE_KEY, OFF_LOOP_BYTES, counted_then_parsed
from service.dataplane.recording import note_model
from service.errors import ApiError, error_response, http_error_of
from service.middleware import header
from service.schemas import BatchRequest, StepRequest
from service.step_responses import rest_step

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")  # deps.NAME_PATTERN, max_length 128
_VERSION = re.compile(r"[1-9][0-9]{0,9}")
_MAX_VERSION = 2**31 - 1
_V1 = re.compile(r"/v1/models/([^/]+)/(predict|predict/batch|echo)")
_STEP = re.compile(r"/v1/models/([^/]+)/sequences/([A-Za-z0-9._:-]{1,128})")
_V2 = re.compile(r"/v2/models/([^/]+)(?:/versions/([^/]+))?/infer")


@dataclass(frozen=True)
class Route:
    """What the access line and the metrics label a request with (FastAPI's route path)."""

    path: str


@dataclass(frozen=True)
class DirectRoute:
    route: Route
    operation: str  # predict, predict/batch, echo, infer, step
    name: str
    version: int | None = None
    alias: str | None = None
    sequence_id: str | None = None


_ROUTES = {
    op: Route(f"/v1/models/{{name}}/{op}") for op in ("predict", "predict/batch", "echo")
} | {
    "infer": Route("/v2/models/{name}/infer"),
    "infer-version": Route("/v2/models/{name}/versions/{version}/infer"),
    "step": Route("/v1/models/{name}/sequences/{sequence_id}"),
}


def _version(text: str | None) -> int | bool | None:
    """A path or query version as FastAPI reads it; False when it would refuse it."""
    if text is None:
        return None
    if _VERSION.fullmatch(text) is None or int(text) > _MAX_VERSION:
        return False
    return int(text)


def direct_route(scope: Scope, echo: bool) -> DirectRoute | None:
    """The model work this module answers, or None (the FastAPI route answers it)."""
    path: str = scope.get("path", "")
    if (found := _V2.fullmatch(path)) is not None:
        name, text = found.groups()
        version = _version(text)
        if _NAME.fullmatch(name) is None or version is False or scope.get("query_string"):
            return None  # the v2 route takes no query: whatever came, FastAPI answers it
        route = _ROUTES["infer" if text is None else "infer-version"]
        return DirectRoute(route, "infer", name, version or None)
    sequence_id = None
    if (found := _V1.fullmatch(path)) is not None:
        name, operation = found.groups()
    elif scope.get("method") == "POST" and (found := _STEP.fullmatch(path)) is not None:
        (name, sequence_id), operation = found.groups(), "step"
    else:
        return None
    if _NAME.fullmatch(name) is None or (operation == "echo" and not echo):
        return None
    query = parse_qsl(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True)
    given = dict(query)
    if len(given) != len(query) or not set(given) <= {"version", "alias"}:
        return None
    version, alias = _version(given.get("version")), given.get("alias")
    if version is False or (alias is not None and _NAME.fullmatch(alias) is None):
        return None
    return DirectRoute(_ROUTES[operation], operation, name, version or None, alias, sequence_id)


def inflated(raw: bytes, encoding: str, limit: int) -> bytes:
    """The body as sent, inflated if the client compressed it (gzip or deflate); the HTTP
    entry inflates every model request's body before its turn (its cost is its
    inflated size), so the routes below it see plain bodies."""
    encoding = encoding.strip().lower()
    if encoding in ("", "identity"):
        return raw
    if encoding not in ("gzip", "deflate"):
        raise ApiError(
            415,
            "unsupported_media_type",
            f"Content-Encoding {encoding!r} is not supported",
            field="Content-Encoding",
            allowed=["identity", "gzip", "deflate"],
        )
    inflater = zlib.decompressobj(zlib.MAX_WBITS | (16 if encoding == "gzip" else 0))
    try:
        body = inflater.decompress(raw, limit + 1)
    except zlib.error as error:
        raise ApiError(
            422, "invalid_request", f"bad {encoding} body: {error}", field="body"
        ) from error
    if len(body) > limit:
        raise ApiError(413, "body_too_large", f"inflated body exceeds {limit} bytes", field="body")
    if not inflater.eof:
        raise ApiError(422, "invalid_request", f"truncated {encoding} body", field="body")
    return body


async def infer_response(
    service: Service,
    name: str,
    version: int | None,
    raw: bytes,
    header_length: str | None,
    caller: str,
) -> Response:
    """One v2 infer request's answer (REST), JSON or with the binary part."""
    model = await service.dataplane.resolve(name, version)
    depth = service.settings.max_json_depth
    if len(raw) < OFF_LOOP_BYTES:
        parsed, tail = oip.parse_request(raw, header_length, depth)
    else:  # a large body is parsed in a worker thread: health answers meanwhile
        parsed, tail = await anyio.to_thread.run_sync(oip.parse_request, raw, header_length, depth)
    answer = await v2.infer(service, model, version, parsed, tail, caller)
    model = answer.model
    note_model(model.name, model.version)
    header, binary = oip.response_body(
        model.name, model.version, parsed.id, answer.arrays, answer.chosen, answer.parameters
    )
    if not binary:
        return Response(header, media_type="application/json")
    return Response(
        header + binary,
        media_type="application/octet-stream",
        headers={"Inference-Header-Content-Length": str(len(header))},
    )


async def _step_response(
    service: Service, route: DirectRoute, raw: bytes, scope: Scope, caller: str
) -> Response:
    """One REST sequence step, as ``service/routes/sequences.py``'s route answers it: the
    model known before the body is read (404 first), then the step through the engine."""
    service.registry.served(route.name)
    body = await counted_then_parsed(
        service, raw, header(scope, b"content-type"), StepRequest, None
    )
    assert route.sequence_id is not None
    answer = await rest_step(
        service, route.name, route.sequence_id, body, route.version, route.alias, caller
    )
    return Response(answer.model_dump_json().encode(), media_type="application/json")


async def _v1_response(service: Service, route: DirectRoute, raw: bytes, scope: Scope) -> Response:
    plane = service.dataplane
    model = await plane.resolve(route.name, route.version, route.alias)
    scope[MODEL_SCOPE_KEY] = model
    content_type = header(scope, b"content-type")
    if route.operation == "predict/batch":
        batch = await counted_then_parsed(service, raw, content_type, BatchRequest, model)
        answer: object = await plane.predict_batch(model, batch)
    else:
        body = await counted_then_parsed(service, raw, content_type, Sequence, model)
        answer = await (plane.echo if route.operation == "echo" else plane.predict)(model, body)
    return Response(answer.model_dump_json().encode(), media_type="application/json")  # type: ignore[attr-defined]


async def answer(
    service: Service,
    route: DirectRoute,
    raw: bytes,
    caller: str,
    scope: Scope,
    receive: Receive,
    send: Send,
) -> None:
    """Answer ``route`` for ``caller``'s body ``raw``, already read and admitted."""
    scope["route"] = route.route
    try:
        if route.operation == "infer":  # a compressed body came inflated (http_entry.py)
            length = header(scope, b"inference-header-content-length")
            response = await infer_response(service, route.name, route.version, raw, length, caller)
        elif route.operation == "step":
            response = await _step_response(service, route, raw, scope, caller)
        else:
            response = await _v1_response(service, route, raw, scope)
    except Exception as error:
        api = http_error_of(error)
        if api is None:
            raise  # a bug: the request-context middleware logs it and answers 500
        response = error_response(api)
    await response(scope, receive, send)
