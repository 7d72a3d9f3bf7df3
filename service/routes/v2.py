"""The Open Inference Protocol (KServe v2) over HTTP, as Triton's client speaks it.

Inputs and outputs are the ONNX graph's own tensors (x, edge_index,
edge_type, graph_sizes in; recognition_probs, prediction_probs out), so a
client that featurizes itself — or any KServe v2 tooling — can use the
service without the scene-graph JSON. ``/versions/{v}`` picks a version;
without it the default version answers, exactly as ``/v1`` does. The
protocol itself (metadata, infer, the sequence extension) lives in
:mod:`service.v2`, shared with gRPC; this router only reads the
HTTP body (inflating gzip or deflate) and writes the HTTP response.
"""

from __future__ import annotations

import zlib
from typing import Annotated, Any

import anyio.to_thread
from fastapi import APIRouter, Path, Request
from fastapi.responses import Response
from pydantic import BaseModel

from service import oip, v2
from service.bodies import OFF_LOOP_BYTES
from service.deps import CallerDep, ModelName, StateDep
from service.errors import ApiError, responses
from service.failures import version_not_found
from service.middleware import note_model
from service.v2 import ModelMetadata, ServerMetadata

router = APIRouter(prefix="/v2", tags=["open inference protocol (v2)"])

VersionPath = Annotated[int, Path(ge=1, le=2**31 - 1, description="Version number.")]
ERRORS = responses(404, 422, 503)


class Live(BaseModel):
    live: bool


class Ready(BaseModel):
    ready: bool


class ModelReady(BaseModel):
    name: str
    version: str
    ready: bool


@router.get("", summary="Server metadata")
async def server_metadata() -> ServerMetadata:
    return v2.server_metadata()


@router.get("/health/live", summary="Server liveness")
async def live() -> Live:
    return Live(live=True)


@router.get("/health/ready", summary="Server readiness", responses=responses(503))
async def ready(state: StateDep) -> Ready:
    if not state.registry.ready:
        raise ApiError(503, "not_ready", "default models are not loaded yet")
    return Ready(ready=True)


@router.get("/models/{name}", summary="Model metadata (default version)", responses=ERRORS)
async def model_metadata(name: ModelName, state: StateDep) -> ModelMetadata:
    model = await state.registry.get(name)
    return v2.model_metadata(name, model.manifest, state.registry.served(name).versions)


@router.get(
    "/models/{name}/versions/{version}",
    summary="Model metadata (one version; with API keys, a key needed)",
    responses=responses(401, 404, 422, 503),
)
async def version_metadata(
    name: ModelName, version: VersionPath, state: StateDep, _: CallerDep
) -> ModelMetadata:
    served = state.registry.served(name)
    manifest = served.manifests.get(version)
    if manifest is None:
        raise version_not_found(name, version, served.versions)
    return v2.model_metadata(name, manifest, [version])


@router.get("/models/{name}/ready", summary="Model readiness (default version)", responses=ERRORS)
async def model_ready(name: ModelName, state: StateDep) -> ModelReady:
    model = await state.registry.get(name)
    return ModelReady(name=name, version=str(model.version), ready=True)


@router.get(
    "/models/{name}/versions/{version}/ready",
    summary="Model readiness (one version; loads it if needed: with API keys, a key needed)",
    responses=responses(401, 404, 422, 503),
)
async def version_ready(
    name: ModelName, version: VersionPath, state: StateDep, _: CallerDep
) -> ModelReady:
    model = await state.registry.get(name, version)
    return ModelReady(name=name, version=str(model.version), ready=True)


async def _body(request: Request, limit: int) -> bytes:
    """The request body, inflated if the client compressed it (gzip or deflate)."""
    raw = await request.body()
    encoding = request.headers.get("content-encoding", "identity").strip().lower()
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
        inflated = inflater.decompress(raw, limit + 1)
    except zlib.error as error:
        raise ApiError(
            422, "invalid_request", f"bad {encoding} body: {error}", field="body"
        ) from error
    if len(inflated) > limit:
        raise ApiError(413, "body_too_large", f"inflated body exceeds {limit} bytes", field="body")
    if not inflater.eof:
        raise ApiError(422, "invalid_request", f"truncated {encoding} body", field="body")
    return inflated


async def _infer(
    request: Request, state: StateDep, name: str, version: int | None, caller: str
) -> Response:
    model = await state.registry.get(name, version)  # 404 / 503 before the body is read
    note_model(model.name, model.version)
    settings = state.settings
    raw = await _body(request, settings.max_body_bytes)
    header_length = request.headers.get("inference-header-content-length")
    if len(raw) < OFF_LOOP_BYTES:
        parsed, tail = oip.parse_request(raw, header_length, settings.max_json_depth)
    else:  # a large body is parsed in a worker thread: health answers meanwhile
        parsed, tail = await anyio.to_thread.run_sync(
            oip.parse_request, raw, header_length, settings.max_json_depth
        )
    answer = await v2.infer(state, model, version, parsed, tail, caller)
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


INFER_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/InferenceRequest"}},
            "application/octet-stream": {
                "schema": {"type": "string", "format": "binary"},
            },
        },
        "description": "JSON, or (binary tensor data extension) a JSON header of "
        "Inference-Header-Content-Length bytes followed by the inputs' raw little-endian bytes.",
    },
    "responses": {
        "200": {
            "description": "Output tensors (binary part when binary data was asked for).",
            "content": {
                "application/json": {"schema": {"$ref": "#/components/schemas/InferenceResponse"}},
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
            },
        }
    },
}
INFER_ERRORS = responses(401, 404, 409, 413, 415, 422, 429, 503)


@router.post(
    "/models/{name}/infer",
    summary="Run the default version on graph tensors",
    openapi_extra=INFER_DOC,
    responses=INFER_ERRORS,
)
async def infer(request: Request, name: ModelName, state: StateDep, caller: CallerDep) -> Response:
    return await _infer(request, state, name, None, caller)


@router.post(
    "/models/{name}/versions/{version}/infer",
    summary="Run one version on graph tensors",
    openapi_extra=INFER_DOC,
    responses=INFER_ERRORS,
)
async def infer_version(
    request: Request, name: ModelName, version: VersionPath, state: StateDep, caller: CallerDep
) -> Response:
    return await _infer(request, state, name, version, caller)


def openapi_components() -> dict[str, Any]:
    """The request and response schemas the infer routes reference, for ``components``."""
    schemas: dict[str, Any] = {}
    for model in (oip.InferenceRequest, oip.InferenceResponse):
        schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas.update(schema.pop("$defs", {}))
        schemas[model.__name__] = schema
    return schemas
