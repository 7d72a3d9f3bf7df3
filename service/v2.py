"""The Open Inference Protocol (KServe v2) without a transport: metadata, and infer with
its sequence extension — written once for REST (``service/routes/v2.py``) and gRPC
(``service/grpc/server.py``), which only decode their wire format into an
:class:`~service.oip.InferenceRequest` and encode :class:`InferAnswer` back.

An infer request is held to the same cost limits as ``/v1``: its tensors'
nodes and edges (N + E, ``GNET_MAX_REQUEST_EDGES`` and
``GNET_MAX_REQUEST_WORK``), checked once they are decoded and before
onnxruntime sees them. A request naming a sequence (Triton's
``sequence_id``/``sequence_start``/``sequence_end``) is one step of the
caller's sequence of that id.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as package_version
from typing import Any

import numpy as np
from pydantic import BaseModel, Field

from model_store import Manifest
from scene_graph import GraphArrays, Keyframe
from scene_graph.chain_spec import ChainSpec, parse_spec
from scene_graph.contract import (
    GRAPH_INPUTS,
    HEAD_OUTPUTS,
    SEGMENT_COLUMNS,
    SEGMENT_OUTPUT,
    TensorSpec,
)
from service import oip
from service.assembly import Service
from service.failures import InvalidInput, Unavailable, public
from service.runtime import LoadedModel, ModelLoadError, model_contracts
from service.sequences.parameters import (
    STATE_PARAMETER,
    SequenceParameters,
    sequence_parameters,
)
from service.tensors import decode_inputs, decode_keyframe

EXTENSIONS = ["binary_tensor_data", "sequence"]
log = logging.getLogger("gnet.service")


class ServerMetadata(BaseModel):
    name: str
    version: str
    extensions: list[str]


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


def gnet_version() -> str:
    try:
        return package_version("gnet")
    except PackageNotFoundError:
        return "unknown"


def server_metadata() -> ServerMetadata:
    return ServerMetadata(name="gnet", version=gnet_version(), extensions=EXTENSIONS)


def model_metadata(name: str, manifest: Manifest, versions: list[int]) -> ModelMetadata:
    try:
        _, contract, _, _ = model_contracts(manifest)
    except ModelLoadError as error:
        log.warning("%s:%s has no usable contract: %s", name, manifest.version, error)
        raise Unavailable(
            f"{name}:{manifest.version} cannot be described ({public(error)})",
            code="model_unavailable",
            field="version",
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
        parameters={
            "family": manifest.family,
            "state": [st.model_dump() for st in contract.state],
            **_segments_parameter(manifest),
        },
    )


def _segments_parameter(manifest: Manifest) -> dict[str, Any]:
    """A model answering in segments: what a sequence step's ``segment`` output holds."""
    try:
        spec = parse_spec(manifest.family, manifest.input_spec)
    except ValueError:
        return {}
    if not isinstance(spec, ChainSpec) or spec.segments is None:
        return {}
    return {
        "segments": {
            "output": SEGMENT_OUTPUT,
            "datatype": "INT64",
            "shape": [1, len(SEGMENT_COLUMNS)],
            "columns": list(SEGMENT_COLUMNS),
            "in": "sequence steps (parameters.sequence_id); -1 where no segment has ended",
            "switch_cost": spec.segments.switch_cost,
            "rule": spec.segments.rule,
            "settle_keyframes": spec.segments.settle_keyframes,
            "settle_cost": spec.segments.settle_cost,
            "young_keyframes": spec.segments.young_keyframes,
            "young_reliability": spec.segments.young_reliability,
            "reliability_floor": spec.segments.reliability_floor,
        }
    }


@dataclass(frozen=True)
class InferAnswer:
    model: LoadedModel
    arrays: dict[str, np.ndarray]
    """The chosen outputs by name."""
    chosen: list[tuple[str, bool]]
    """Output name, and whether the client asked for it as binary data."""
    parameters: dict[str, Any] | None


def outputs_of(model: LoadedModel, in_sequence: bool) -> list[str]:
    """The outputs a request may ask for: in a sequence the state stays on the server."""
    if not in_sequence:
        return model.output_names
    heads = [HEAD_OUTPUTS[head] for head in model.classes]
    return heads + ([SEGMENT_OUTPUT] if model.predictor.segments is not None else [])


def _decoded(
    service: Service, parsed: oip.InferenceRequest, tail: bytes, model: LoadedModel, state: bool
) -> dict[str, np.ndarray]:
    settings = service.settings
    contract = model.contract
    if not state:  # a sequence step: the graph tensors only, the server keeps the state
        contract = contract.model_copy(
            update={"inputs": [t for t in contract.inputs if t.name in GRAPH_INPUTS], "state": []}
        )
    feeds = decode_inputs(
        parsed, tail, contract, model.spec, settings.max_batch, settings.max_body_bytes
    )
    if "edge_index" in feeds:  # graph tensors (a chain model's are event features, B rows)
        nodes, edges = feeds["x"].shape[0], feeds["edge_index"].shape[1]
        service.limits.totals(nodes, edges, "inputs")
    return feeds


async def infer(
    service: Service,
    model: LoadedModel,
    version: int | None,
    parsed: oip.InferenceRequest,
    tail: bytes,
    caller: str,
) -> InferAnswer:
    """One v2 infer request of ``caller`` to ``model`` (resolved by the transport from
    ``version``, before it read the body); a sequence step when its parameters name one."""
    name = model.name
    sequence = sequence_parameters(parsed.parameters)
    if sequence is not None and not sequence.start:  # a live sequence's step: its own version
        model = service.sequences.pinned(name, sequence.sequence_id, caller) or model
    chosen = oip.select_outputs(parsed, outputs_of(model, sequence is not None))
    names = [n for n, _ in chosen]
    if sequence is None:
        feeds = _decoded(service, parsed, tail, model, state=True)
        arrays = await service.batcher.infer(model, feeds, names)
        return InferAnswer(model, {n: arrays[n] for n in names}, chosen, None)
    keyframes: list[Keyframe] = []
    window = None
    if model.predictor.steps_read_keyframes:  # the server featurizes: the input is a keyframe
        keyframes = [decode_keyframe(parsed, tail)]
        service.limits.keyframes(keyframes)
    else:
        window = GraphArrays(**_decoded(service, parsed, tail, model, state=False))
    model, arrays, token = await _sequence_step(
        service, name, version, sequence, keyframes, window, caller
    )
    return InferAnswer(model, {n: arrays[n] for n in names}, chosen, {STATE_PARAMETER: token})


async def _sequence_step(
    service: Service,
    name: str,
    version: int | None,
    sequence: SequenceParameters,
    keyframes: list[Keyframe],
    window: GraphArrays | None,
    caller: str,
) -> tuple[LoadedModel, dict[str, np.ndarray], str]:
    """One step: the newest window's tensors (Triton's implicit state: the server keeps
    the rest), or a chain model's keyframe. Output name → [1, C], and the state token."""
    try:
        answer = await service.sequences.step(
            name,
            sequence.sequence_id,
            keyframes,
            start=sequence.start,
            end=sequence.end,
            token=sequence.state,
            version=version,
            window=window,
            caller=caller,
        )
    except InvalidInput as error:
        if error.field != "state":
            raise
        # The token travels as a request parameter here, not as a body field.
        field = f"parameters.{STATE_PARAMETER}"
        raise type(error)(error.message, code=error.code, field=field) from error
    arrays = {HEAD_OUTPUTS.get(h, h): p[np.newaxis] for h, p in answer.probabilities.items()}
    return answer.model, arrays, answer.token
