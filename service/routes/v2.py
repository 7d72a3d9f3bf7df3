"""The Open Inference Protocol (KServe v2) over HTTP, as Triton's client speaks it.

Inputs and outputs are the ONNX graph's own tensors (x, edge_index,
edge_type, graph_sizes in; recognition_probs, prediction_probs out), so a
client that featurizes itself — or any KServe v2 tooling — can use the
service without the scene-graph JSON. ``/versions/{v}`` picks a version;
without it the default version answers, exactly as ``/v1`` does.
"""

from __future__ import annotations

import zlib
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as package_version
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Path, Request
from fastapi.responses import Response
from pydantic import BaseModel, Field

from model_store import Manifest
from scene_graph import GraphArrays, Keyframe
from scene_graph.contract import GRAPH_INPUTS, HEAD_OUTPUTS, TensorSpec
from service import oip
from service.assembly import Service
from service.deps import ModelName, StateDep
from service.errors import ApiError, responses
from service.failures import InvalidInput, version_not_found
from service.middleware import note_model
from service.runtime import LoadedModel, ModelLoadError, model_contracts
from service.sequences.parameters import (
    STATE_PARAMETER,
    SequenceParameters,
    sequence_parameters,
)
from service.tensors import decode_inputs, decode_keyframe

router = APIRouter(prefix="/v2", tags=["open inference protocol (v2)"])

VersionPath = Annotated[int, Path(ge=1, le=2**31 - 1, description="Version number.")]
ERRORS = responses(404, 422, 503)
EXTENSIONS = ["binary_tensor_data", "sequence"]


class ServerMetadata(BaseModel):
    name: str
    version: str
    extensions: list[str]


class Live(BaseModel):
    live: bool


class Ready(BaseModel):
    ready: bool


class ModelReady(BaseModel):
    name: str
    version: str
    ready: bool


class TensorMetadata(BaseModel):
    name: str
    datatype: str
    shape: list[int]


class ModelMetadata(BaseModel):
    name: str
    versions: list[str]
    platform: str
    inputs: list[TensorMetadata]
    outputs: list[TensorMetadata]
    parameters: dict[str, Any] = Field(
        description="The model's family, and its state tensors (fed back from step to step: "
        "a state output is the next request's state input; zeros before the first keyframe)."
    )


def _gnet_version() -> str:
    try:
        return package_version("gnet")
    except PackageNotFoundError:
        return "unknown"


@router.get("", summary="Server metadata")
async def server_metadata() -> ServerMetadata:
    return ServerMetadata(name="gnet", version=_gnet_version(), extensions=EXTENSIONS)


@router.get("/health/live", summary="Server liveness")
async def live() -> Live:
    return Live(live=True)


@router.get("/health/ready", summary="Server readiness", responses=responses(503))
async def ready(state: StateDep) -> Ready:
    if not state.registry.ready:
        raise ApiError(503, "not_ready", "default models are not loaded yet")
    return Ready(ready=True)


def _metadata(name: str, manifest: Manifest, versions: list[int]) -> ModelMetadata:
    try:
        _, contract, _, _ = model_contracts(manifest)
    except ModelLoadError as error:
        raise ApiError(
            503, "model_unavailable", f"{name}:{manifest.version}: {error}", field="version"
        ) from error

    def listed(tensors: list[TensorSpec]) -> list[TensorMetadata]:
        return [
            TensorMetadata(
                name=t.name, datatype=oip.DATATYPES[t.dtype], shape=oip.metadata_shape(t)
            )
            for t in tensors
        ]

    return ModelMetadata(
        name=name,
        versions=[str(v) for v in versions],
        platform="onnxruntime_onnx",
        inputs=listed(contract.inputs),
        outputs=listed(contract.outputs),
        parameters={"family": manifest.family, "state": [st.model_dump() for st in contract.state]},
    )


@router.get("/models/{name}", summary="Model metadata (default version)", responses=ERRORS)
async def model_metadata(name: ModelName, state: StateDep) -> ModelMetadata:
    model = await state.registry.get(name)
    return _metadata(name, model.manifest, state.registry.served(name).versions)


@router.get(
    "/models/{name}/versions/{version}", summary="Model metadata (one version)", responses=ERRORS
)
async def version_metadata(name: ModelName, version: VersionPath, state: StateDep) -> ModelMetadata:
    served = state.registry.served(name)
    manifest = served.manifests.get(version)
    if manifest is None:
        raise version_not_found(name, version, served.versions)
    return _metadata(name, manifest, [version])


@router.get("/models/{name}/ready", summary="Model readiness (default version)", responses=ERRORS)
async def model_ready(name: ModelName, state: StateDep) -> ModelReady:
    model = await state.registry.get(name)
    return ModelReady(name=name, version=str(model.version), ready=True)


@router.get(
    "/models/{name}/versions/{version}/ready",
    summary="Model readiness (one version; loads it if needed)",
    responses=ERRORS,
)
async def version_ready(name: ModelName, version: VersionPath, state: StateDep) -> ModelReady:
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


async def _infer(request: Request, state: StateDep, name: str, version: int | None) -> Response:
    model = await state.registry.get(name, version)
    note_model(model.name, model.version)
    settings = state.settings
    raw = await _body(request, settings.max_body_bytes)
    parsed, tail = oip.parse_request(raw, request.headers.get("inference-header-content-length"))
    sequence = sequence_parameters(parsed.parameters)
    chosen = oip.select_outputs(parsed, outputs_of(model, sequence is not None))
    parameters = None
    if sequence is not None:  # the sequence extension: this window is one step
        arrays, model, token = await sequence_step(
            state, model, name, version, sequence, parsed, tail
        )
        parameters = {STATE_PARAMETER: token}
    else:
        feeds = decode_inputs(
            parsed, tail, model.contract, model.spec, settings.max_batch, settings.max_body_bytes
        )
        arrays = await state.batcher.infer(model, feeds, [n for n, _ in chosen])
    arrays = {n: arrays[n] for n, _ in chosen}
    header, binary = oip.response_body(
        model.name, model.version, parsed.id, arrays, chosen, parameters
    )
    if not binary:
        return Response(header, media_type="application/json")
    return Response(
        header + binary,
        media_type="application/octet-stream",
        headers={"Inference-Header-Content-Length": str(len(header))},
    )


def outputs_of(model: LoadedModel, in_sequence: bool) -> list[str]:
    """The outputs a request may ask for: in a sequence the state stays on the server."""
    if not in_sequence:
        return model.output_names
    return [HEAD_OUTPUTS[head] for head in model.classes]


async def sequence_step(
    state: Service,
    model: LoadedModel,
    name: str,
    version: int | None,
    sequence: SequenceParameters,
    parsed: oip.InferenceRequest,
    tail: bytes,
) -> tuple[dict[str, np.ndarray], LoadedModel, str]:
    """One step of a sequence from v2 tensors (REST and gRPC): the inputs are the newest
    window's graph tensors only; the server keeps the state (Triton's implicit state),
    so a stateful family's ``state`` input is not sent. Output name → [1, C], and the
    state token after this step (``parameters.sequence_state``)."""
    settings = state.settings
    keyframes: list[Keyframe] = []
    window = None
    if model.family == "chain":  # the server featurizes: the step's input is the keyframe
        keyframes = [decode_keyframe(parsed, tail)]
    else:
        graph_only = model.contract.model_copy(
            update={
                "inputs": [t for t in model.contract.inputs if t.name in GRAPH_INPUTS],
                "state": [],
            }
        )
        feeds = decode_inputs(
            parsed, tail, graph_only, model.spec, settings.max_batch, settings.max_body_bytes
        )
        window = GraphArrays(**feeds)
    try:
        answer = await state.sequences.step(
            name,
            sequence.sequence_id,
            keyframes,
            start=sequence.start,
            end=sequence.end,
            token=sequence.state,
            version=version,
            window=window,
        )
    except InvalidInput as error:
        if error.field != "state":
            raise
        # The token travels as a request parameter here, not as a body field.
        field = f"parameters.{STATE_PARAMETER}"
        raise type(error)(error.message, code=error.code, field=field) from error
    model = answer.model
    note_model(model.name, model.version)
    arrays = {HEAD_OUTPUTS[h]: p[np.newaxis] for h, p in answer.probabilities.items()}
    return arrays, model, answer.token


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


@router.post(
    "/models/{name}/infer",
    summary="Run the default version on graph tensors",
    openapi_extra=INFER_DOC,
    responses=responses(404, 409, 413, 415, 422, 429, 503),
)
async def infer(request: Request, name: ModelName, state: StateDep) -> Response:
    return await _infer(request, state, name, None)


@router.post(
    "/models/{name}/versions/{version}/infer",
    summary="Run one version on graph tensors",
    openapi_extra=INFER_DOC,
    responses=responses(404, 409, 413, 415, 422, 429, 503),
)
async def infer_version(
    request: Request, name: ModelName, version: VersionPath, state: StateDep
) -> Response:
    return await _infer(request, state, name, version)


def openapi_components() -> dict[str, Any]:
    """The request and response schemas the infer routes reference, for ``components``."""
    schemas: dict[str, Any] = {}
    for model in (oip.InferenceRequest, oip.InferenceResponse):
        schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
        schemas.update(schema.pop("$defs", {}))
        schemas[model.__name__] = schema
    return schemas
