"""Protobuf in and out, and the one mapping of failures to gRPC status codes
(:data:`STATUS`, over the domain errors of :mod:`service.failures`: the shared
modules raise nothing HTTP-shaped, so there is no HTTP table to translate).

A ``ModelInferRequest`` is turned into the very :class:`~service.oip.InferenceRequest`
the REST route validates (raw contents become the binary tensor data
extension's tail), so both protocols decode and check tensors with the same
code (:func:`service.tensors.decode_inputs`).
"""

from __future__ import annotations

from typing import Any

import grpc
import numpy as np
from pydantic import ValidationError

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
from service.fields import field_from_loc
from service.grpc import grpc_predict_v2_pb2 as pb
from service.oip import WIRE, InferenceRequest, wire_datatype

STATUS: dict[type[ServiceError], grpc.StatusCode] = {
    NotFound: grpc.StatusCode.NOT_FOUND,
    InvalidInput: grpc.StatusCode.INVALID_ARGUMENT,
    SequenceUnknown: grpc.StatusCode.FAILED_PRECONDITION,
    QuotaExceeded: grpc.StatusCode.RESOURCE_EXHAUSTED,
    Unauthenticated: grpc.StatusCode.UNAUTHENTICATED,
    Unavailable: grpc.StatusCode.UNAVAILABLE,
    NonFiniteOutput: grpc.StatusCode.INVALID_ARGUMENT,
}


def status_of(error: Exception) -> tuple[grpc.StatusCode, str, str]:
    """The status code, the message (naming code and field) and the code of a failure."""
    if isinstance(error, ServiceError):
        code = next(
            (STATUS[k] for k in type(error).__mro__ if k in STATUS), grpc.StatusCode.INTERNAL
        )
        name, message, field = error.code, error.message, error.field
    elif isinstance(error, FeaturizationError):
        code, name, message, field = (
            grpc.StatusCode.INVALID_ARGUMENT,
            "invalid_graph",
            error.message,
            error.field,
        )
    else:
        return grpc.StatusCode.INTERNAL, "internal error; see the server log", "internal_error"
    where = f", field {field}" if field else ""
    return code, f"{message} [{name}{where}]", name


def parameters_of(entries: Any) -> dict[str, Any]:
    """A protobuf ``map<string, InferParameter>`` as a plain dict."""
    values: dict[str, Any] = {}
    for key, parameter in entries.items():
        which = parameter.WhichOneof("parameter_choice")
        values[key] = getattr(parameter, which) if which else None
    return values


_CONTENTS = {"FP32": "fp32_contents", "INT64": "int64_contents"}


def infer_request(request: pb.ModelInferRequest) -> tuple[InferenceRequest, bytes]:
    """The REST route's request and binary tail for a gRPC ``ModelInferRequest``."""
    raw = list(request.raw_input_contents)
    if raw and len(raw) != len(request.inputs):
        raise InvalidInput(
            f"{len(raw)} raw_input_contents for {len(request.inputs)} inputs",
            field="raw_input_contents",
        )
    inputs = []
    for i, tensor in enumerate(request.inputs):
        entry: dict[str, Any] = {
            "name": tensor.name,
            "shape": list(tensor.shape),
            "datatype": tensor.datatype,
            "parameters": parameters_of(tensor.parameters),
        }
        if raw:
            entry["parameters"]["binary_data_size"] = len(raw[i])
        elif tensor.datatype in _CONTENTS:
            entry["data"] = list(getattr(tensor.contents, _CONTENTS[tensor.datatype]))
        elif tensor.datatype == "BYTES":  # a chain model's keyframe JSON
            entry["data"] = [b.decode("utf-8", "replace") for b in tensor.contents.bytes_contents]
        inputs.append(entry)
    outputs = [{"name": o.name, "parameters": parameters_of(o.parameters)} for o in request.outputs]
    document = {
        "id": request.id or None,
        "parameters": parameters_of(request.parameters),
        "inputs": inputs,
        "outputs": outputs or None,
    }
    try:
        parsed = InferenceRequest.model_validate(document)
    except ValidationError as error:
        first = error.errors(include_url=False)[0]
        raise InvalidInput(str(first["msg"]), field=field_from_loc(first["loc"])) from error
    return parsed, b"".join(raw)


def infer_response(
    name: str,
    version: int,
    request_id: str | None,
    arrays: dict[str, np.ndarray],
    parameters: dict[str, str] | None = None,
) -> pb.ModelInferResponse:
    """Outputs as raw little-endian FP32 (what Triton answers and its client reads); a
    segment model's ``segment`` as INT64."""
    response = pb.ModelInferResponse(model_name=name, model_version=str(version), id=request_id)
    for key, value in (parameters or {}).items():
        response.parameters[key].string_param = value
    for output, array in arrays.items():
        datatype = wire_datatype(array)
        data = np.ascontiguousarray(array, dtype=WIRE[datatype])
        response.outputs.add(name=output, datatype=datatype, shape=list(data.shape))
        response.raw_output_contents.append(data.tobytes())
    return response
