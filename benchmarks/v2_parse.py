"""In-process: what a v2 body costs to parse and decode, before and after the fast paths.

For the real MANIAC test windows, one window a request and 64 a request
(``/predict/batch``'s size), as v2 JSON and as v2 binary tensor data:
``oip.parse_request`` + ``tensors.decode_inputs`` now, against the code they
replaced (``json.loads`` then ``model_validate``; each value's type checked in
Python), written out here. The two alternate call by call, median of many
calls; the v1 scene-graph parse and featurization of the same windows are
timed beside them, as is onnxruntime on the same tensors.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.common import build_store, load_inputs, save, table
from benchmarks.v2_bodies import v2_binary, v2_json, windows
from model_store import ModelStore
from scene_graph import batch_graphs, featurize_last_window
from service import oip, tensors
from service.bodies import parse_body
from service.runtime import load_model
from service.schemas import BatchRequest


def old_from_json(values: list[Any], datatype: str, rank: int, where: str) -> np.ndarray:
    flat = tensors._flatten(values, rank, where)
    if datatype == "INT64":
        if not all(type(v) is int and -(2**63) <= v < 2**63 for v in flat):
            raise ValueError(where)
        return np.asarray(flat, dtype=np.int64)
    if not all(type(v) in (int, float) for v in flat):
        raise ValueError(where)
    with np.errstate(over="ignore"):
        return np.asarray(flat, dtype=np.float64).astype(np.float32)


def old_parse(raw: bytes) -> oip.InferenceRequest:
    return oip.InferenceRequest.model_validate(json.loads(raw))


def alternate(calls: dict[str, Callable[[Any], object]], items: list[Any], rounds: int) -> dict:
    """Median µs per call of each, the calls interleaved item by item."""
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for item in items:
            for name, call in calls.items():
                started = time.perf_counter()
                call(item)
                times[name].append(time.perf_counter() - started)
    return {name: 1e6 * statistics.median(t) for name, t in times.items()}


def main() -> None:
    store = build_store()
    found = ModelStore(store).load("maniac")
    model = load_model(ModelStore(store), "maniac", found.version, 1)
    chosen = windows(store, "maniac", load_inputs().maniac_bodies)
    contract, spec = model.contract, model.graph_spec

    def decode(parsed: oip.InferenceRequest, tail: bytes = b"") -> object:
        return tensors.decode_inputs(parsed, tail, contract, spec, 64, 1 << 22)

    def old_decode(raw: bytes) -> object:
        # The old checks differ from decode_inputs only in _from_json: swap it in.
        real = tensors._from_json
        tensors._from_json = old_from_json
        try:
            return decode(old_parse(raw))
        finally:
            tensors._from_json = real

    results: dict[str, Any] = {}
    for size in (1, 64):
        groups = [chosen[i : i + size] for i in range(0, len(chosen) - size + 1, max(1, size // 4))]
        graphs = [batch_graphs([w.graph for w in g]) for g in groups]
        json_bodies = [json.dumps(v2_json(g)).encode() for g in graphs]
        binary = [v2_binary(g) for g in graphs]
        v1 = [json.dumps({"instances": [w.body for w in g]}).encode() for g in groups]

        def v1_parse_featurize(raw: bytes) -> object:
            body = parse_body(raw, "application/json", BatchRequest)
            return [featurize_last_window(s, spec) for s in body.instances]

        rounds = 3 if size == 1 else 2
        results[f"{size}"] = {
            **alternate(
                {
                    "v2 JSON, before": old_decode,
                    "v2 JSON, now": lambda raw: decode(oip.parse_request(raw, None)[0]),
                },
                json_bodies,
                rounds,
            ),
            **alternate(
                {"v2 binary": lambda b: decode(*oip.parse_request(b[0], str(b[1])))},
                binary,
                rounds,
            ),
            **alternate({"v1 scene graphs: parse + featurize": v1_parse_featurize}, v1, rounds),
            **alternate({"onnxruntime (the model)": lambda g: model.run(g.feeds())}, graphs, 1),
            "body_bytes_v2_json": statistics.median(len(b) for b in json_bodies),
            "body_bytes_v2_binary": statistics.median(len(b[0]) for b in binary),
            "body_bytes_v1": statistics.median(len(b) for b in v1),
        }
    names = [k for k in results["1"] if not k.startswith("body_bytes")]
    rows = [[n, f"{results['1'][n]:,.0f}", f"{results['64'][n]:,.0f}"] for n in names]
    print(table(["µs per request", "1 window", "64 windows"], rows))
    save("v2_parse", {"microseconds_per_request": results})


if __name__ == "__main__":
    main()
