"""The Open Inference Protocol (KServe v2) bodies: the request envelope and the response.

Two encodings of the same request are accepted, as Triton's own client sends
them: plain JSON with row-major ``data`` lists, and the *binary tensor data*
extension — a JSON header of ``Inference-Header-Content-Length`` bytes, then
the inputs' raw bytes (decoded by :mod:`service.tensors`). Outputs go as JSON
unless ``binary_data_output`` (request) or ``binary_data`` (one output) asks
for raw bytes, as Triton answers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from scene_graph.contract import TensorSpec
from service.dataplane.parsing import parse_json
from service.failures import InvalidInput
from service.fields import field_from_loc

# The contract's dtypes by their Open Inference Protocol names, and their bytes on the wire.
DATATYPES = {"float32": "FP32", "int64": "INT64"}
WIRE: dict[str, np.dtype[Any]] = {"FP32": np.dtype("<f4"), "INT64": np.dtype("<i8")}


def metadata_shape(tensor: TensorSpec) -> list[int]:
    """The contract's shape as v2 metadata gives it: -1 for a dynamic dimension."""
    return [d if isinstance(d, int) else -1 for d in tensor.shape]


class TensorInput(BaseModel):
    name: str = Field(max_length=64)
    shape: list[int] = Field(max_length=8)
    datatype: str = Field(max_length=16)
    parameters: dict[str, Any] | None = None
    data: list[Any] | None = Field(default=None, description="Row-major, flat or nested.")


class RequestedOutput(BaseModel):
    name: str = Field(max_length=64)
    parameters: dict[str, Any] | None = None


class InferenceRequest(BaseModel):
    """``inputs``: x FP32 [N, F], edge_index INT64 [2, E], edge_type INT64 [E], graph_sizes
    INT64 [B]; for a temporal model also state FP32 [B, S] (see the model's metadata)."""

    id: str | None = Field(default=None, max_length=256)
    parameters: dict[str, Any] | None = None
    inputs: list[TensorInput] = Field(min_length=1, max_length=16)
    outputs: list[RequestedOutput] | None = Field(default=None, max_length=16)


class TensorOutput(BaseModel):
    name: str
    datatype: str
    shape: list[int]
    parameters: dict[str, Any] | None = None
    data: list[float] | None = None


class InferenceResponse(BaseModel):
    model_config = ConfigDict(protected_namespaces=())

    model_name: str
    model_version: str
    id: str | None = None
    parameters: dict[str, Any] | None = None
    outputs: list[TensorOutput]


def parse_request(
    raw: bytes, header_length: str | None, max_depth: int = 32
) -> tuple[InferenceRequest, bytes]:
    """Split off the binary part (if any) and validate the JSON header (at most
    ``max_depth`` deep: :mod:`service.dataplane.parsing`)."""
    size = len(raw)
    if header_length is not None:
        if not header_length.isdigit() or not 0 < int(header_length) <= size:
            raise InvalidInput(
                f"Inference-Header-Content-Length {header_length!r} is not in 1…{size}",
                field="Inference-Header-Content-Length",
                code="invalid_request",
            )
        size = int(header_length)
    header = raw[:size]
    try:
        # pydantic-core parses and validates in one pass, 2-3x faster than json.loads and
        # then model_validate (benchmarks/README.md). Anything it refuses goes the old way,
        # which gives the exact old error (or accepts what only the plain parse accepts).
        return InferenceRequest.model_validate_json(header), raw[size:]
    except ValidationError:
        pass
    document = parse_json(header, max_depth, "body")
    try:
        request = InferenceRequest.model_validate(document)
    except ValidationError as error:
        first = error.errors()[0]
        raise InvalidInput(
            first["msg"], field=field_from_loc(first["loc"]), code="invalid_request"
        ) from error
    return request, raw[size:]


def wire_datatype(array: np.ndarray) -> str:
    """An output's datatype on the wire: INT64 for integers (a segment), else FP32."""
    return "INT64" if np.issubdtype(array.dtype, np.integer) else "FP32"


def select_outputs(request: InferenceRequest, available: list[str]) -> list[tuple[str, bool]]:
    """Which outputs to return, and whether each goes as binary data."""
    binary_default = bool((request.parameters or {}).get("binary_data_output", False))
    if request.outputs is None:
        return [(name, binary_default) for name in available]
    chosen = []
    for i, output in enumerate(request.outputs):
        if output.name not in available:
            raise InvalidInput(
                f"unknown output {output.name!r}",
                field=f"outputs[{i}].name",
                allowed=available,
                code="invalid_tensor",
            )
        parameters = output.parameters or {}
        if parameters.get("classification"):
            raise InvalidInput(
                "the classification extension is not supported",
                field=f"outputs[{i}].parameters.classification",
                code="unsupported",
            )
        chosen.append((output.name, bool(parameters.get("binary_data", binary_default))))
    return chosen


def response_body(
    model_name: str,
    version: int,
    request_id: str | None,
    arrays: dict[str, np.ndarray],
    chosen: list[tuple[str, bool]],
    parameters: dict[str, Any] | None = None,
) -> tuple[bytes, bytes]:
    """The JSON header and the binary part (empty when everything went as JSON)."""
    outputs, binary = [], []
    for name, as_binary in chosen:
        datatype = wire_datatype(arrays[name])
        array = np.ascontiguousarray(arrays[name], dtype=WIRE[datatype])
        entry = TensorOutput(name=name, datatype=datatype, shape=list(array.shape))
        if as_binary:
            raw = array.tobytes()
            entry.parameters = {"binary_data_size": len(raw)}
            binary.append(raw)
        elif datatype == "INT64":
            entry.data = [int(v) for v in array.ravel()]
        else:
            entry.data = [float(v) for v in array.ravel()]
        outputs.append(entry)
    response = InferenceResponse(
        model_name=model_name,
        model_version=str(version),
        id=request_id,
        parameters=parameters,
        outputs=outputs,
    )
    return response.model_dump_json(exclude_none=True).encode(), b"".join(binary)
