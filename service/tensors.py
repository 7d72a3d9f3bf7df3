"""Input tensors of a v2 infer request, decoded and checked as one graph batch.

Each input arrives either as a JSON ``data`` list (row-major, flat or nested
as its shape) or, with the binary tensor data extension, as raw little-endian
bytes sized by ``parameters.binary_data_size``, in input order after the JSON
header. Every check names the offending field, and the graph checks (shapes,
dtypes, finite values, indices in range, edges inside one graph,
``graph_sizes`` summing to N) all happen before onnxruntime sees anything: a
malformed tensor is a 422 (:class:`~service.failures.InvalidInput`), never a
crash inside the model.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import ValidationError

from scene_graph import GraphArrays, InputSpec, Keyframe
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import CHAIN_INPUT, GRAPH_INPUTS, GraphContract, TensorSpec
from service.failures import InvalidInput, LimitExceeded
from service.oip import DATATYPES, WIRE, InferenceRequest, TensorInput


def _flatten(values: list[Any], depth: int, where: str) -> list[Any]:
    if not any(isinstance(v, list) for v in values):
        return values
    if depth <= 1 or not all(isinstance(v, list) for v in values):
        raise InvalidInput("data nests deeper than the shape", field=where, code="invalid_tensor")
    return [x for v in values for x in _flatten(v, depth - 1, where)]


def _from_json(values: list[Any], datatype: str, rank: int, where: str) -> np.ndarray:
    # The exact types of all values in one pass in C (``set(map(type, …))``): a flat list
    # of numbers, the usual case, is checked 2-3x faster than value by value in Python.
    kinds = set(map(type, values))
    flat = values
    if list in kinds:
        flat = _flatten(values, rank, where)
        kinds = set(map(type, flat))
    if datatype == "INT64":
        if not kinds <= {int}:
            raise InvalidInput("INT64 data must be integers", field=where, code="invalid_tensor")
        try:
            return np.asarray(flat, dtype=np.int64)
        except OverflowError as error:  # an integer beyond int64
            raise InvalidInput(
                "INT64 data must be integers", field=where, code="invalid_tensor"
            ) from error
    if not kinds <= {int, float}:
        raise InvalidInput("FP32 data must be numbers", field=where, code="invalid_tensor")
    try:
        with np.errstate(over="ignore"):  # beyond FP32 becomes inf, refused as non-finite
            return np.asarray(flat, dtype=np.float64).astype(np.float32)
    except OverflowError as error:  # an integer beyond any float
        raise InvalidInput("FP32 value out of range", field=where, code="invalid_tensor") from error


def _tensor(
    tensor: TensorInput, want: TensorSpec, i: int, tail: bytes, offset: int, max_elements: int
) -> tuple[np.ndarray, int]:
    """Decode input ``i``; returns the array and the new offset into the binary part."""
    where = f"inputs[{i}]"
    datatype, rank = DATATYPES[want.dtype], len(want.shape)
    dtype = WIRE[datatype].newbyteorder("=")
    if tensor.datatype != datatype:
        raise InvalidInput(
            f"{tensor.name} must be {datatype}, got {tensor.datatype!r}",
            field=f"{where}.datatype",
            allowed=[datatype],
            code="invalid_tensor",
        )
    if len(tensor.shape) != rank or any(d < 0 for d in tensor.shape):
        raise InvalidInput(
            f"{tensor.name} must have {rank} non-negative dimensions, got {tensor.shape}",
            field=f"{where}.shape",
            code="invalid_tensor",
        )
    count = math.prod(tensor.shape)
    if count > max_elements:  # more values than the body could carry
        raise LimitExceeded(f"{count} elements exceed the body limit", field=f"{where}.shape")
    binary_size = (tensor.parameters or {}).get("binary_data_size")
    if binary_size is not None:
        expected = count * WIRE[datatype].itemsize
        if type(binary_size) is not int or binary_size != expected:
            raise InvalidInput(
                f"binary_data_size {binary_size!r} is not {expected} (shape {tensor.shape})",
                field=f"{where}.parameters.binary_data_size",
                code="invalid_tensor",
            )
        if offset + expected > len(tail):
            raise InvalidInput(
                "binary data is shorter than declared", field=where, code="invalid_tensor"
            )
        chunk = tail[offset : offset + expected]
        array = np.frombuffer(chunk, dtype=WIRE[datatype]).astype(dtype)
        offset += expected
    elif tensor.data is not None:
        array = _from_json(tensor.data, datatype, rank, f"{where}.data")
        if array.size != count:
            raise InvalidInput(
                f"{array.size} values for shape {tensor.shape} ({count} expected)",
                field=f"{where}.data",
                code="invalid_tensor",
            )
    else:
        raise InvalidInput("no data and no binary_data_size", field=where, code="invalid_tensor")
    return np.ascontiguousarray(array.reshape(tensor.shape)), offset


def decode_inputs(
    request: InferenceRequest,
    tail: bytes,
    contract: GraphContract,
    spec: InputSpec | ChainSpec,
    max_batch: int,
    max_bytes: int,
) -> dict[str, np.ndarray]:
    """The contract's input tensors by name, checked against each other and the model's spec."""
    expected = {t.name: t for t in contract.inputs}
    arrays: dict[str, np.ndarray] = {}
    index: dict[str, int] = {}
    offset = 0
    for i, tensor in enumerate(request.inputs):
        if tensor.name not in expected:
            raise InvalidInput(
                f"unknown input {tensor.name!r}",
                field=f"inputs[{i}].name",
                allowed=list(expected),
                code="invalid_tensor",
            )
        if tensor.name in arrays:
            raise InvalidInput(
                f"input {tensor.name} given twice", field=f"inputs[{i}]", code="invalid_tensor"
            )
        arrays[tensor.name], offset = _tensor(
            tensor, expected[tensor.name], i, tail, offset, max_bytes
        )
        index[tensor.name] = i
    if missing := [name for name in expected if name not in arrays]:
        raise InvalidInput(
            f"missing input(s) {', '.join(missing)}", field="inputs", code="invalid_tensor"
        )
    if offset != len(tail):
        raise InvalidInput(
            f"{len(tail) - offset} bytes of binary data belong to no input",
            field="body",
            code="invalid_tensor",
        )
    if not isinstance(spec, InputSpec):
        return {CHAIN_INPUT: _check_features(arrays[CHAIN_INPUT], index[CHAIN_INPUT], max_batch)}
    graph = _check_graph(arrays, index, spec, max_batch)
    feeds = graph.feeds()
    for state in contract.state:
        feeds[state.input] = _check_state(
            arrays[state.input], index[state.input], graph, state.shape
        )
    return feeds


KEYFRAME_INPUT = "keyframe"


def decode_keyframe(request: InferenceRequest, tail: bytes) -> Keyframe:
    """A chain model's sequence step: one BYTES input ``keyframe`` [1] holding a keyframe's
    JSON, as ``data`` (REST JSON, gRPC ``bytes_contents``) or as one length-prefixed element
    of the binary part (tritonclient's serialised BYTES)."""
    where = "inputs[0]"
    if len(request.inputs) != 1 or request.inputs[0].name != KEYFRAME_INPUT:
        raise InvalidInput(
            f"a chain model's sequence step takes one input {KEYFRAME_INPUT!r} (BYTES [1])",
            field="inputs",
            allowed=[KEYFRAME_INPUT],
            code="invalid_tensor",
        )
    tensor = request.inputs[0]
    if tensor.datatype != "BYTES" or tensor.shape != [1]:
        raise InvalidInput(
            f"{KEYFRAME_INPUT} must be BYTES [1], got {tensor.datatype} {tensor.shape}",
            field=f"{where}.datatype",
            code="invalid_tensor",
        )
    if (tensor.parameters or {}).get("binary_data_size") is not None:
        size = int.from_bytes(tail[:4], "little") if len(tail) >= 4 else -1
        if size < 0 or 4 + size != len(tail):
            raise InvalidInput(
                "binary data is not one length-prefixed element", field=where, code="invalid_tensor"
            )
        text: Any = tail[4:]
    elif tensor.data is not None and len(tensor.data) == 1:
        text = tensor.data[0]
    else:
        raise InvalidInput(
            "one keyframe JSON expected", field=f"{where}.data", code="invalid_tensor"
        )
    try:
        return Keyframe.model_validate_json(text)
    except ValidationError as error:
        first = error.errors(include_url=False)[0]
        loc = ".".join(str(part) for part in first["loc"])
        field = f"{where}.data" + (f".{loc}" if loc else "")
        raise InvalidInput(str(first["msg"]), field=field, code="invalid_tensor") from error


def _check_features(array: np.ndarray, i: int, max_batch: int) -> np.ndarray:
    """A chain model's event features: 1 … max_batch rows, every value finite."""
    if not 1 <= array.shape[0] <= max_batch:
        raise InvalidInput(
            f"features must hold 1 … {max_batch} rows, got {array.shape[0]}",
            field=f"inputs[{i}].shape",
            code="invalid_tensor",
        )
    if not np.all(np.isfinite(array)):
        raise InvalidInput(
            "features hold a non-finite value", field=f"inputs[{i}].data", code="invalid_tensor"
        )
    return array


def _check_state(array: np.ndarray, i: int, graph: GraphArrays, shape: list[int]) -> np.ndarray:
    """A state input: one row of the contract's size per graph, every value finite."""
    want = [graph.num_graphs, *shape]
    if list(array.shape) != want:
        raise InvalidInput(
            f"state must be {want} (one row per graph), got {[*array.shape]}",
            field=f"inputs[{i}].shape",
            code="invalid_tensor",
        )
    if not np.all(np.isfinite(array)):
        raise InvalidInput(
            "state holds a non-finite value", field=f"inputs[{i}].data", code="invalid_tensor"
        )
    return array


def _check_graph(
    arrays: dict[str, np.ndarray], index: dict[str, int], spec: InputSpec, max_batch: int
) -> GraphArrays:
    x, edges, types, sizes = (arrays[n] for n in GRAPH_INPUTS)

    def fail(name: str, part: str, message: str) -> InvalidInput:
        return InvalidInput(message, field=f"inputs[{index[name]}].{part}", code="invalid_tensor")

    nodes, features = x.shape
    if features != spec.num_node_features or nodes == 0:
        raise fail("x", "shape", f"x must be [N ≥ 1, {spec.num_node_features}], got {[*x.shape]}")
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x.ravel()))[0])
        raise fail("x", "data", f"x holds a non-finite value at flat index {bad}")
    if edges.shape[0] != 2:
        raise fail("edge_index", "shape", f"edge_index must be [2, E], got {[*edges.shape]}")
    if types.shape[0] != edges.shape[1]:
        raise fail(
            "edge_type", "shape", f"edge_type has {types.shape[0]} values for E = {edges.shape[1]}"
        )
    if not 1 <= sizes.shape[0] <= max_batch:
        raise fail("graph_sizes", "shape", f"graph_sizes must hold 1 … {max_batch} graphs")
    # Each size in 1 … N before summing, so that no sum can wrap around int64.
    if np.any(sizes < 1) or np.any(sizes > nodes) or int(sizes.sum()) != nodes:
        raise fail("graph_sizes", "data", f"graph_sizes must be ≥ 1 each and sum to N = {nodes}")
    if edges.size and (edges.min() < 0 or edges.max() >= nodes):
        raise fail("edge_index", "data", f"edge_index values must lie in [0, {nodes})")
    if types.size and (types.min() < 0 or types.max() >= spec.num_edge_types):
        raise fail("edge_type", "data", f"edge_type values must lie in [0, {spec.num_edge_types})")
    graph_of = np.repeat(np.arange(sizes.shape[0]), sizes)
    if edges.size and np.any(graph_of[edges[0]] != graph_of[edges[1]]):
        raise fail("edge_index", "data", "an edge joins nodes of two different graphs")
    return GraphArrays(x=x, edge_index=edges, edge_type=types, graph_sizes=sizes)
