"""Before anything is timed: every server answers every window as onnxruntime does in-process.

The reference is ``model.onnx`` in an onnxruntime session of this process
(one intra-op thread), one window a call. Each server and each payload form
(v2 JSON, v2 binary, v1 scene graphs, v2 gRPC) is sent every MANIAC test
window and every MSRC-9 graph, one request each; the largest |Δp| of any
output must be ≤ 1e-5, or the benchmark stops.
"""

from __future__ import annotations

import json
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from benchmarks.v2_bodies import Window, v2_binary, v2_json

TOLERANCE = 1e-5
Probabilities = dict[str, np.ndarray]


def reference(onnx: Path, chosen: list[Window], threads: int) -> list[Probabilities]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    session = ort.InferenceSession(str(onnx), options, providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    return [dict(zip(names, session.run(names, w.graph.feeds()), strict=True)) for w in chosen]


def _post(url: str, body: bytes, headers: dict[str, str]) -> Any:
    request = urllib.request.Request(url, body, headers)
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


def _v2(answer: dict[str, Any]) -> Probabilities:
    return {o["name"]: np.asarray(o["data"], dtype=np.float64) for o in answer["outputs"]}


def _ask(url: str, form: str, name: str, window: Window) -> Probabilities:
    infer = f"{url}/v2/models/{name}/infer"
    if form == "v1":
        body = json.dumps(window.body).encode()
        answer = _post(
            f"{url}/v1/models/{name}/predict", body, {"Content-Type": "application/json"}
        )
        return {
            f"{head}_probs": np.asarray(list(answer[head]["probabilities"].values()))
            for head in ("recognition", "prediction")
            if answer.get(head)
        }
    if form == "v2-binary":
        raw, length = v2_binary(window.graph)
        headers = {
            "Content-Type": "application/octet-stream",
            "Inference-Header-Content-Length": str(length),
        }
        return _v2(_post(infer, raw, headers))
    if form == "v2-grpc":
        return _grpc(url, name, window)
    body = json.dumps(v2_json(window.graph)).encode()
    return _v2(_post(infer, body, {"Content-Type": "application/json"}))


def _grpc(target: str, name: str, window: Window) -> Probabilities:
    import grpc

    from benchmarks.grpc_load import METHOD, request_bytes
    from service.grpc import grpc_predict_v2_pb2 as pb

    with grpc.insecure_channel(target) as channel:
        raw = channel.unary_unary(METHOD)(request_bytes(name, window.graph.feeds()), timeout=30)
    answer = pb.ModelInferResponse.FromString(raw)
    if answer.raw_output_contents:
        return {
            o.name: np.frombuffer(data, dtype="<f4").astype(np.float64)
            for o, data in zip(answer.outputs, answer.raw_output_contents, strict=True)
        }
    return {o.name: np.asarray(o.contents.fp32_contents, dtype=np.float64) for o in answer.outputs}


def check_parity(
    url: str, form: str, name: str, chosen: list[Window], expected: list[Probabilities]
) -> float:
    """The largest |Δp| against in-process onnxruntime over every window; stops above 1e-5."""
    worst = 0.0
    for window, want in zip(chosen, expected, strict=True):
        got = _ask(url, form, name, window)
        for output, array in want.items():
            if output not in got:
                raise SystemExit(f"{url} ({form}, {name}) answered without {output}")
            worst = max(worst, float(np.abs(got[output] - array.ravel()).max()))
    if worst > TOLERANCE:
        raise SystemExit(f"{url} ({form}, {name}): max |Δp| {worst:.2e} > {TOLERANCE}")
    return worst
