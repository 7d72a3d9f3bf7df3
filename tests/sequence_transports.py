"""One demo streamed keyframe by keyframe over each transport, as a client would.

Each driver returns the answer after every keyframe as head → probabilities
(class order of the manifest), and for a model answering in segments also
``segment`` → its five columns (:data:`scene_graph.contract.SEGMENT_COLUMNS`), so
the tests compare transports with one another and with
``POST /v1/models/{name}/predict`` on the prefix.
"""

from __future__ import annotations

import json
import queue
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
import tritonclient.grpc as triton_grpc
import tritonclient.http as triton_http
from websockets.sync.client import connect

from scene_graph import GraphArrays, InputSpec, Sequence, featurize_last_window

Answer = dict[str, np.ndarray]
HEADS = {"recognition": "recognition_probs", "prediction": "prediction_probs"}


def probabilities(result: dict[str, Any], classes: dict[str, list[str]]) -> Answer:
    answer = {
        head: np.array([result[head]["probabilities"][c] for c in names])
        for head, names in classes.items()
        if result.get(head) is not None
    }
    segment = result.get("segment")
    if segment is not None:
        names = classes["recognition"]
        ended = segment["ended"] or {"action": None, "start": -1, "end": -1}
        answer["segment"] = np.array(
            [
                names.index(segment["action"]),
                segment["since"],
                names.index(ended["action"]) if ended["action"] is not None else -1,
                ended["start"],
                ended["end"],
            ]
        )
    return answer


def keyframes_of(demo: Sequence) -> list[dict[str, Any]]:
    return list(demo.model_dump(mode="json")["keyframes"])


def predict_prefixes(
    http: httpx.Client, model: str, demo: Sequence, classes: dict[str, list[str]]
) -> list[Answer]:
    """``/predict`` on every prefix of ``demo``: what every stream must answer."""
    frames, answers = keyframes_of(demo), []
    for t in range(len(frames)):
        response = http.post(f"/v1/models/{model}/predict", json={"keyframes": frames[: t + 1]})
        assert response.status_code == 200, response.text
        answers.append(probabilities(response.json(), classes))
    return answers


def stream_rest(
    http: httpx.Client, model: str, demo: Sequence, classes: dict[str, list[str]], sid: str
) -> list[Answer]:
    answers = []
    frames = keyframes_of(demo)
    for t, frame in enumerate(frames):
        body = {"keyframes": [frame], "start": t == 0, "end": t == len(frames) - 1}
        response = http.post(f"/v1/models/{model}/sequences/{sid}", json=body)
        assert response.status_code == 200, response.text
        reply = response.json()
        assert reply["step"] == t + 1 and reply["ended"] == (t == len(frames) - 1)
        answers.append(probabilities(reply, classes))
    return answers


def stream_websocket(
    url: str, model: str, demo: Sequence, classes: dict[str, list[str]]
) -> list[Answer]:
    answers = []
    with connect(f"{url.replace('http://', 'ws://')}/v1/models/{model}/stream") as ws:
        for t, frame in enumerate(keyframes_of(demo)):
            ws.send(json.dumps(frame))
            reply = json.loads(ws.recv(timeout=30))
            assert reply.get("step") == t + 1, reply
            answers.append(probabilities(reply, classes))
    return answers


def _tensors(graph: GraphArrays, module: Any) -> list[Any]:
    inputs = []
    for name, array in graph.feeds().items():
        datatype = "FP32" if array.dtype == np.float32 else "INT64"
        tensor = module.InferInput(name, list(array.shape), datatype)
        tensor.set_data_from_numpy(array)
        inputs.append(tensor)
    return inputs


def windows(demo: Sequence, spec: InputSpec) -> list[GraphArrays]:
    """The newest window after each keyframe: what a v2 sequence client sends."""
    frames = demo.keyframes
    return [
        featurize_last_window(Sequence(keyframes=frames[: t + 1]), spec) for t in range(len(frames))
    ]


def step_inputs(demo: Sequence, spec: InputSpec | None, module: Any) -> list[list[Any]]:
    """Each step's v2 inputs: the newest window's tensors for a graph family, or, for a chain
    model (``spec`` None: the server featurizes), the keyframe's JSON as one BYTES element."""
    if spec is not None:
        return [_tensors(graph, module) for graph in windows(demo, spec)]
    steps = []
    for frame in keyframes_of(demo):
        tensor = module.InferInput("keyframe", [1], "BYTES")
        tensor.set_data_from_numpy(np.array([json.dumps(frame).encode()], dtype=np.object_))
        steps.append([tensor])
    return steps


def _arrays(result: Any, classes: dict[str, list[str]]) -> Answer:
    answer = {head: result.as_numpy(HEADS[head])[0] for head in classes}
    segment = result.as_numpy("segment")
    if segment is not None:
        answer["segment"] = segment[0]
    return answer


def stream_v2_http(
    url: str,
    model: str,
    demo: Sequence,
    spec: InputSpec | None,
    classes: dict[str, list[str]],
    sid: str,
) -> list[Answer]:
    """``tritonclient.http`` with its own ``sequence_id`` / start / end, unchanged."""
    client = triton_http.InferenceServerClient(url.removeprefix("http://"))
    try:
        steps = step_inputs(demo, spec, triton_http)
        return [
            _arrays(
                client.infer(
                    model,
                    inputs,
                    sequence_id=sid,
                    sequence_start=t == 0,
                    sequence_end=t == len(steps) - 1,
                ),
                classes,
            )
            for t, inputs in enumerate(steps)
        ]
    finally:
        client.close()


def stream_grpc(
    address: str,
    model: str,
    demo: Sequence,
    spec: InputSpec | None,
    classes: dict[str, list[str]],
    sid: int,
) -> list[Answer]:
    """``tritonclient.grpc``'s ``start_stream`` / ``async_stream_infer`` (ModelStreamInfer)."""
    client = triton_grpc.InferenceServerClient(address)
    replies: queue.Queue[tuple[Any, Any]] = queue.Queue()
    callback: Callable[..., None] = lambda result, error: replies.put((result, error))  # noqa: E731
    client.start_stream(callback=callback)
    try:
        answers = []
        steps = step_inputs(demo, spec, triton_grpc)
        for t, inputs in enumerate(steps):
            client.async_stream_infer(
                model,
                inputs,
                sequence_id=sid,
                sequence_start=t == 0,
                sequence_end=t == len(steps) - 1,
            )
            result, error = replies.get(timeout=30)
            assert error is None, error
            answers.append(_arrays(result, classes))
        return answers
    finally:
        client.stop_stream()
        client.close()


def max_difference(got: list[Answer], want: list[Answer]) -> float:
    assert len(got) == len(want)
    return max(float(np.abs(g[h] - w[h]).max()) for g, w in zip(got, want, strict=True) for h in w)
