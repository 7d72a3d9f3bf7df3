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

from typing import Annotated, Any

from fastapi import APIRouter, Path, Request
from fastapi.responses import Response
from pydantic import BaseModel

from service import oip, v2
from service.deps import CallerDep, ModelName, StateDep
from service.errors import ApiError, responses
from service.failures import version_not_found
from service.http_direct import infer_response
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


async def _infer(
    request: Request, state: StateDep, name: str, version: int | None, caller: str
) -> Response:
    """What the data plane's HTTP entry answers directly (``service/http_direct.py``),
    for a request it left to FastAPI."""
    raw = await request.body()  # inflated already, if it came compressed (http_entry.py)
    length = request.headers.get("inference-header-content-length")
    return await infer_response(state, name, version, raw, length, caller)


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
