"""The v2 parse fast paths agree with the plain definitions they replace.

``oip.parse_request`` validates with pydantic-core's own JSON parser first and
falls back to ``json.loads`` + ``model_validate``; ``tensors._from_json``
checks value types in one C pass. Both must accept, refuse and word errors
exactly as the straightforward code did (written out again here as the
reference), on the bodies a client may send, odd ones included.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from service import oip
from service.errors import ApiError, as_api_error, field_from_loc
from service.failures import ServiceError
from service.tensors import _from_json


def reference_parse(raw: bytes) -> oip.InferenceRequest:
    """What ``parse_request`` did before the fast path: json.loads, then model_validate."""
    try:
        document = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as error:
        message = f"body is not valid JSON: {error}"
        raise ApiError(422, "invalid_request", message, field="body") from error
    try:
        return oip.InferenceRequest.model_validate(document)
    except ValidationError as error:
        first = error.errors()[0]
        field = field_from_loc(first["loc"])
        raise ApiError(422, "invalid_request", first["msg"], field=field) from error


def reference_from_json(values: list[Any], datatype: str, rank: int) -> np.ndarray:
    """What ``_from_json`` did before: nested lists flattened, each value's type checked."""

    def flatten(v: list[Any], depth: int) -> list[Any]:
        if not any(isinstance(x, list) for x in v):
            return v
        if depth <= 1 or not all(isinstance(x, list) for x in v):
            raise ApiError(422, "invalid_tensor", "data nests deeper than the shape", field="w")
        return [y for x in v for y in flatten(x, depth - 1)]

    flat = flatten(values, rank)
    if datatype == "INT64":
        if not all(type(v) is int and -(2**63) <= v < 2**63 for v in flat):
            raise ApiError(422, "invalid_tensor", "INT64 data must be integers", field="w")
        return np.asarray(flat, dtype=np.int64)
    if not all(type(v) in (int, float) for v in flat):
        raise ApiError(422, "invalid_tensor", "FP32 data must be numbers", field="w")
    try:
        with np.errstate(over="ignore"):
            return np.asarray(flat, dtype=np.float64).astype(np.float32)
    except OverflowError as error:
        raise ApiError(422, "invalid_tensor", "FP32 value out of range", field="w") from error


def _outcome(call: Any) -> Any:
    try:
        return ("ok", call())
    except ServiceError as failure:  # the parser raises domain errors; HTTP maps them
        error = as_api_error(failure)
        return ("error", error.status, error.code, error.message, error.field)
    except ApiError as error:
        return ("error", error.status, error.code, error.message, error.field)


X = {"name": "x", "shape": [2, 2], "datatype": "FP32", "data": [0.5, 1, -2.0, 3e38]}
BODIES = [
    {"inputs": [X]},
    {"id": "r1", "inputs": [X], "outputs": [{"name": "recognition_probs"}]},
    {"inputs": [{**X, "data": [[0.5, 1], [-2.0, 3e38]]}]},  # nested as the shape
    {"inputs": [{**X, "shape": [2.0, 2]}]},  # a float dimension, as lax pydantic takes it
    {"inputs": [{**X, "data": [2**70, 1, 2, 3]}]},  # an integer beyond int64
    {"inputs": [{**X, "data": [1e39, 1, 2, 3]}]},
    {"inputs": [{**X, "parameters": {"binary_data_size": 16}, "data": None}]},
    {"inputs": [X, X], "parameters": {"binary_data_output": True}},
    {"inputs": []},  # too few
    {"inputs": "x"},
    {"inputs": [{**X, "shape": "2"}]},
    {"inputs": [{**X, "name": 7}]},
    {"inputs": [{**X, "name": "n" * 65}]},
    {},
    [],
]
RAW = [
    b'{"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [NaN]}]}',
    b'{"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [Infinity]}]}',
    b'{"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [1], "data": [2]}]}',
    b'{"inputs": [{"name": "x\\ud800", "shape": [1], "datatype": "FP32", "data": [1]}]}',
    b'{"inputs": [',
    b"",
    b"\xff\xfe",
    '{"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [1]}]}'.encode("utf-16"),
    b'{"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [1]}]} trailing',
    b'  {"inputs": [{"name": "x", "shape": [1], "datatype": "FP32", "data": [-0.0]}]}  ',
]


@pytest.mark.parametrize("raw", [json.dumps(b).encode() for b in BODIES] + RAW)
def test_parse_request_matches_json_loads_then_validate(raw: bytes) -> None:
    # repr: NaN compares unequal to itself, its repr does not
    fast = _outcome(lambda: repr(oip.parse_request(raw, None)[0].model_dump()))
    reference = _outcome(lambda: repr(reference_parse(raw).model_dump()))
    assert fast == reference, raw


def test_parse_request_keeps_the_binary_part() -> None:
    header = json.dumps({"inputs": [X]}).encode()
    parsed, tail = oip.parse_request(header + b"\x00\x01rest", str(len(header)))
    assert parsed.inputs[0].data == X["data"] and tail == b"\x00\x01rest"


VALUES: list[tuple[list[Any], str, int]] = [
    ([0.5, 1, -2.0], "FP32", 1),
    ([[0.5, 1], [2.0, 3.0]], "FP32", 2),
    ([[0.5, 1], 2.0], "FP32", 2),  # mixed nesting
    ([[[0.5]]], "FP32", 2),  # deeper than the shape
    ([True, 1.0], "FP32", 1),
    ([None, 1.0], "FP32", 1),
    (["1.5"], "FP32", 1),
    ([2**1100], "FP32", 1),  # beyond any float
    ([1e39], "FP32", 1),  # beyond FP32: inf
    ([], "FP32", 1),
    ([0, 5, -(2**63)], "INT64", 1),
    ([[0, 1], [1, 0]], "INT64", 2),
    ([2**63], "INT64", 1),
    ([-(2**63) - 1], "INT64", 1),
    ([1.0], "INT64", 1),
    ([True], "INT64", 1),
    ([[1], [True]], "INT64", 2),
    ([], "INT64", 1),
]


@pytest.mark.parametrize(("values", "datatype", "rank"), VALUES)
def test_from_json_matches_the_value_by_value_check(
    values: list[Any], datatype: str, rank: int
) -> None:
    fast = _outcome(lambda: _from_json(values, datatype, rank, "w"))
    reference = _outcome(lambda: reference_from_json(values, datatype, rank))
    if fast[0] == "ok" and reference[0] == "ok":
        np.testing.assert_array_equal(fast[1], reference[1])
        assert fast[1].dtype == reference[1].dtype
    else:
        assert fast == reference
