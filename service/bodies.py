"""Request bodies of ``/v1``, parsed from the raw bytes by pydantic in one pass.

FastAPI parses a declared body with the standard ``json`` module and then
validates the Python objects; ``TypeAdapter.validate_json`` does both in
pydantic-core, 1.7× faster for a MANIAC window and 1.8× for a 64-instance
batch (``benchmarks/README.md``). The schema is the same
(:class:`scene_graph.Sequence`, :class:`service.schemas.BatchRequest`), errors
become FastAPI's own :class:`RequestValidationError` (so they keep the one
error shape and their field paths), a body whose content type is not JSON is
refused as FastAPI refuses it, and the OpenAPI document still describes the
body (``openapi_extra`` plus :func:`openapi_components`). Routes declare the
body after the model, as FastAPI orders a declared body: an unknown model is
a 404 whatever the body.
"""

from __future__ import annotations

from collections.abc import Callable
from email.message import Message
from typing import TYPE_CHECKING, Annotated, Any, TypeVar, cast

import anyio.to_thread
from fastapi import Depends, Request
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, TypeAdapter, ValidationError

from scene_graph import FeaturizationError, Sequence
from service.dataplane.piecewise import Between, Courtesy, batch_in_pieces, sequence_in_pieces
from service.dataplane.scan import Shallow, check_objects, object_bound, shallow_read
from service.schemas import AliasUpdate, BatchRequest, StepRequest

if TYPE_CHECKING:
    from service.assembly import Service
    from service.runtime import LoadedModel

OFF_LOOP_BYTES = 64 << 10  # a body this large is parsed in a worker thread
MODEL_SCOPE_KEY = "gnet.model"  # the model resolved for the request (service/deps.py)

T = TypeVar("T", bound=BaseModel)

_ADAPTERS: dict[type[BaseModel], TypeAdapter[Any]] = {
    Sequence: TypeAdapter(Sequence),
    BatchRequest: TypeAdapter(BatchRequest),
    StepRequest: TypeAdapter(StepRequest),
    AliasUpdate: TypeAdapter(AliasUpdate),
}


def _is_json(content_type: str | None) -> bool:
    """FastAPI's rule: no content type, ``application/json`` or ``application/*+json``."""
    if not content_type:
        return True
    message = Message()
    message["content-type"] = content_type
    subtype = message.get_content_subtype()
    return message.get_content_maintype() == "application" and (
        subtype == "json" or subtype.endswith("+json")
    )


def parse_body(raw: bytes, content_type: str | None, model: type[T]) -> T:
    """``raw`` validated as ``model``; a :class:`RequestValidationError` otherwise."""
    adapter = _ADAPTERS[model]
    if not raw:
        errors: list[Any] = [{"type": "missing", "loc": ("body",), "msg": "Field required"}]
        raise RequestValidationError(errors, body=None)
    try:
        if _is_json(content_type):
            parsed: T = adapter.validate_json(raw)
        else:  # FastAPI hands such a body over as bytes, which no model accepts
            parsed = adapter.validate_python(raw)
    except ValidationError as error:
        errors = [{**e, "loc": ("body", *e["loc"])} for e in error.errors(include_url=False)]
        raise RequestValidationError(errors, body=raw) from None
    return parsed


async def _counted_then_parsed(request: Request, model_type: type[T]) -> T:
    service = request.app.state.gnet
    model = request.scope.get(MODEL_SCOPE_KEY)
    content_type = request.headers.get("content-type")
    return await counted_then_parsed(service, await request.body(), content_type, model_type, model)


async def counted_then_parsed(
    service: Service,
    raw: bytes,
    content_type: str | None,
    model_type: type[T],
    model: LoadedModel | None,
) -> T:
    """A model request's body: its objects counted from the bytes first (a body that can
    only be refused is never parsed), a large one's cost limits checked on its counts
    under ``model`` (when known), then parsed — off the event loop when large, so that
    health and other requests are answered meanwhile. Counted in
    ``gnet_bodies_parsed_total``."""
    settings = service.settings
    bound = object_bound(settings.max_request_work, settings.max_batch)
    objects = check_objects(raw, bound, settings.max_request_work)
    # Work ≤ objects × a keyframe's units (each keyframe, node and edge is an object): a
    # body that may be over its model's budget is counted by the C scanner, and one that
    # is over refused before pydantic makes objects of it; so is one with a keyframe wider
    # than its model's tracks (a body of few objects is cheap to parse: it is not read).
    may_exceed = model is not None and objects * model.keyframe_work > settings.max_request_work
    if len(raw) >= OFF_LOOP_BYTES and may_exceed and model_type is not StepRequest:
        assert model is not None
        found = shallow_read(raw)
        if found is not None:
            batch = model_type is BatchRequest
            service.limits.counted(found.counts, model.keyframe_work, batch)
            refuse_wide_keyframes(found, model.max_keyframe_nodes, batch)
    service.metrics.bodies_parsed.labels(model_type.__name__).inc()
    if len(raw) < OFF_LOOP_BYTES:
        return parse_body(raw, content_type, model_type)
    # Courteous while another request is in progress (this one is counted in inflight).
    courtesy = Courtesy(lambda: service.admission.inflight > 1)
    return await anyio.to_thread.run_sync(parse_large_body, raw, content_type, model_type, courtesy)


def parse_large_body(
    raw: bytes, content_type: str | None, model_type: type[T], between: Between | None = None
) -> T:
    """:func:`parse_body` for a body of :data:`OFF_LOOP_BYTES` or more, in a worker thread:
    a sequence or a batch is validated a keyframe at a time where it can be
    (:mod:`service.dataplane.piecewise`), ``between`` called between two keyframes (a
    :class:`~service.dataplane.piecewise.Courtesy`), so the event loop runs between the
    pieces instead of waiting out one long parse; the answer is the whole-body parse's."""
    pieces = _IN_PIECES.get(model_type)
    if pieces is not None and _is_json(content_type):
        found = pieces(raw, between)
        if found is not None:
            return cast(T, found)
    return parse_body(raw, content_type, model_type)


_IN_PIECES: dict[type[BaseModel], Callable[[bytes, Between | None], BaseModel | None]] = {
    Sequence: sequence_in_pieces,
    BatchRequest: batch_in_pieces,
}


def refuse_wide_keyframes(found: Shallow, most: int | None, batch: bool) -> None:
    """The first sequence's widest keyframe with more nodes than the model holds tracks
    (``most``), refused before the parse, as the featurization would refuse it after it
    (node ids are unique in a keyframe, so each node is a track)."""
    if most is None:
        return
    for i, (keyframe, nodes) in enumerate(found.widest):
        if nodes > most:
            prefix = f"instances[{i}]." if batch else ""
            raise FeaturizationError(
                f"{prefix}keyframes[{keyframe}].nodes",
                f"{nodes} nodes in one keyframe, more than the {most} tracks this model "
                "holds at once (max_tracks); refused before the body was parsed",
            )


async def sequence_body(request: Request) -> Sequence:
    return await _counted_then_parsed(request, Sequence)


async def batch_body(request: Request) -> BatchRequest:
    return await _counted_then_parsed(request, BatchRequest)


async def step_body(request: Request) -> StepRequest:
    return await _counted_then_parsed(request, StepRequest)


async def alias_body(request: Request) -> AliasUpdate:
    return parse_body(await request.body(), request.headers.get("content-type"), AliasUpdate)


SequenceBody = Annotated[Sequence, Depends(sequence_body)]
AliasBody = Annotated[AliasUpdate, Depends(alias_body)]
BatchBody = Annotated[BatchRequest, Depends(batch_body)]
StepBody = Annotated[StepRequest, Depends(step_body)]


def body_doc(model: type[BaseModel]) -> dict[str, Any]:
    """``openapi_extra`` of a route whose body is ``model``, parsed by hand."""
    schema = {"$ref": f"#/components/schemas/{model.__name__}"}
    return {"requestBody": {"required": True, "content": {"application/json": {"schema": schema}}}}


def openapi_components() -> dict[str, Any]:
    """The body schemas the routes reference, with their definitions, for ``components``."""
    schemas: dict[str, Any] = {}
    for model in _ADAPTERS:
        schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas.update(schema.pop("$defs", {}))
        schemas[model.__name__] = schema
    return schemas
