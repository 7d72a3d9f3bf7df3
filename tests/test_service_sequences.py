"""Sequences through a real ``gnet serve``: one keyframe at a time over v1 REST, the
WebSocket, v2 REST (``tritonclient.http``) and v2 gRPC (``tritonclient.grpc``), for the
windowed GNet and a temporal model; resume on a second process after SIGKILL; bad
input on every transport.

The temporal model is freshly initialised (seeded), not trained, as in
``test_temporal_serving.py``: what is tested is that a stream answers exactly as
``/predict`` on the prefix does, which needs no accuracy.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import pytest
import tritonclient.grpc as triton_grpc
import tritonclient.http as triton_http
from tritonclient.utils import InferenceServerException
from websockets.sync.client import connect

from model_store import ModelStore
from scene_graph import InputSpec, Sequence
from service.grpc import grpc_predict_v2_pb2 as pb
from tests.sequence_transports import (
    HEADS,
    Answer,
    _tensors,
    keyframes_of,
    max_difference,
    predict_prefixes,
    probabilities,
    stream_grpc,
    stream_rest,
    stream_v2_http,
    stream_websocket,
    windows,
)
from tests.service_fixtures import Server, copy_store, error_of, trained_store
from tests.temporal_fixtures import publish_temporal, small_temporal

__all__ = ["trained_store"]

pytestmark = pytest.mark.slow

KEY = "sequence-test-key-0123456789abcdef"
MODELS = ("maniac", "temporal")
TRANSPORTS = ("rest", "websocket", "v2-http", "grpc")


def _publish_temporal(store: ModelStore, data_root: Path) -> None:
    from training.data.maniac import load_split, maniac_spec

    spec = maniac_spec(position_features=True, relation_changes=True)
    demos = [d.sequence for d in load_split(data_root / "maniac", "test")]
    publish_temporal(store, small_temporal(spec, seed=0), spec, demos, data_root)


@pytest.fixture(scope="module")
def store(trained_store: Path, tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    """The trained MANIAC and MSRC-9 models, and a temporal one beside them."""
    root = copy_store(trained_store, tmp_path_factory.mktemp("sequences") / "store")
    _publish_temporal(ModelStore(root), data_root)
    return root


@pytest.fixture(scope="module")
def server(store: Path) -> Iterator[Server]:
    started = Server(store, sequence_key=KEY, max_keyframes="80")
    try:
        yield started
    finally:
        started.stop()


@pytest.fixture(scope="module")
def http(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=60) as client:
        yield client


def grpc_address(server: Server) -> str:
    line = server.wait_for_log(lambda line: line.get("event") == "listening", 5)
    return f"127.0.0.1:{line['grpc_port']}"


@pytest.fixture(scope="module")
def demos(data_root: Path) -> list[Sequence]:
    from training.data.maniac import load_maniac

    return [d.sequence for d in load_maniac(data_root)["test"]]


@pytest.fixture(scope="module")
def models(store: Path) -> dict[str, dict[str, Any]]:
    found = {name: ModelStore(store).load(name).manifest for name in MODELS}
    return {
        name: {"spec": InputSpec(**m.input_spec), "classes": dict(m.classes)}
        for name, m in found.items()
    }


@pytest.fixture(scope="module")
def expected(
    http: httpx.Client, demos: list[Sequence], models: dict[str, dict[str, Any]]
) -> dict[str, list[list[Answer]]]:
    """``/predict`` on every prefix of every MANIAC test demo, per model."""
    return {
        name: [predict_prefixes(http, name, demo, models[name]["classes"]) for demo in demos]
        for name in MODELS
    }


@pytest.mark.parametrize("transport", TRANSPORTS)
@pytest.mark.parametrize("model", MODELS)
def test_streaming_every_keyframe_equals_predict_on_the_prefix(
    server: Server,
    http: httpx.Client,
    demos: list[Sequence],
    models: dict[str, dict[str, Any]],
    expected: dict[str, list[list[Answer]]],
    model: str,
    transport: str,
) -> None:
    spec, classes = models[model]["spec"], models[model]["classes"]
    worst = 0.0
    for i, demo in enumerate(demos):
        if transport == "rest":
            got = stream_rest(http, model, demo, classes, f"{model}-rest-{i}")
        elif transport == "websocket":
            got = stream_websocket(server.url, model, demo, classes)
        elif transport == "v2-http":
            got = stream_v2_http(server.url, model, demo, spec, classes, f"{model}-v2-{i}")
        else:
            got = stream_grpc(grpc_address(server), model, demo, spec, classes, 1000 + i)
        worst = max(worst, max_difference(got, expected[model][i]))
    assert worst <= 1e-5, f"{model} over {transport}: max |Δp| {worst}"
    if model == "temporal":  # the state matters: the last window alone answers otherwise
        from_zero = stream_rest(
            http, model, Sequence(keyframes=demos[0].keyframes[-4:]), classes, "z"
        )
        assert max_difference(from_zero[-1:], expected[model][0][-1:]) > 1e-3
    live = [
        ln for ln in http.get("/metrics").text.splitlines() if ln.startswith("gnet_sequences_live{")
    ]
    assert live and all(ln.endswith(" 0.0") for ln in live), live  # every stream ended


@pytest.mark.parametrize("model", MODELS)
def test_resume_on_a_second_server_after_sigkill(
    store: Path,
    demos: list[Sequence],
    models: dict[str, dict[str, Any]],
    expected: dict[str, list[list[Answer]]],
    model: str,
) -> None:
    """Half a demo on server A, A killed, the rest on B with the last token (same key)."""
    demo, classes, want = demos[1], models[model]["classes"], expected[model][1]
    frames, half = keyframes_of(demo), len(demo.keyframes) // 2
    first = Server(store, sequence_key=KEY, max_keyframes="80")
    try:
        url = f"{first.url}/v1/models/{model}/sequences/robot-7"
        got, token = [], ""
        for t in range(half):
            reply = httpx.post(url, json={"keyframes": [frames[t]], "start": t == 0}).json()
            got.append(probabilities(reply, classes))
            token = reply["state"]
    finally:
        first.proc.kill()  # SIGKILL: no goodbye, the live sequence dies with it
        first.proc.wait(timeout=15)
    second = Server(store, sequence_key=KEY, max_keyframes="80")
    try:
        url = f"{second.url}/v1/models/{model}/sequences/robot-7"
        lost = httpx.post(url, json={"keyframes": [frames[half]]})
        assert lost.status_code == 409
        assert error_of(lost)["code"] == "sequence_unknown" and "never started" in lost.text
        for bad in (token[:-4], token[:20] + ("A" if token[20] != "A" else "B") + token[21:]):
            refused = httpx.post(
                url, json={"keyframes": [frames[half]], "start": True, "state": bad}
            )
            assert refused.status_code == 422 and error_of(refused)["field"] == "state"
        for t in range(half, len(frames)):
            body: dict[str, Any] = {"keyframes": [frames[t]]}
            if t == half:
                body |= {"start": True, "state": token}
            reply = httpx.post(url, json=body).json()
            assert reply["step"] == t + 1, reply
            got.append(probabilities(reply, classes))
        assert max_difference(got, want) <= 1e-5
        # The WebSocket resumes from a token too (its control message).
        ws_url = f"{second.url.replace('http://', 'ws://')}/v1/models/{model}/stream"
        with connect(ws_url) as ws:
            ws.send(json.dumps({"control": "resume", "state": token}))
            assert json.loads(ws.recv(timeout=30))["step"] == half
            ws.send(json.dumps(frames[half]))
            reply = json.loads(ws.recv(timeout=30))
            assert max_difference([probabilities(reply, classes)], want[half : half + 1]) <= 1e-5
    finally:
        second.stop()


@pytest.mark.parametrize("transport", ["v2-http", "grpc"])
@pytest.mark.parametrize("model", MODELS)
def test_v2_steps_carry_a_state_token_that_resumes(
    server: Server,
    demos: list[Sequence],
    models: dict[str, dict[str, Any]],
    expected: dict[str, list[list[Answer]]],
    model: str,
    transport: str,
) -> None:
    """Every v2 step answers ``parameters.sequence_state``; half a demo, then the sequence
    started again from that token (a token resumes its own sequence id only): the answers
    of the demo streamed whole; under another id the token is refused."""
    demo, spec, classes = demos[2], models[model]["spec"], models[model]["classes"]
    graphs, half = windows(demo, spec), len(demo.keyframes) // 2
    if transport == "grpc":
        client: Any = triton_grpc.InferenceServerClient(grpc_address(server))
        module: Any = triton_grpc

        def token_of(result: Any) -> str:
            return str(result.get_response().parameters["sequence_state"].string_param)
    else:
        client = triton_http.InferenceServerClient(server.url.removeprefix("http://"))
        module = triton_http

        def token_of(result: Any) -> str:
            return str(result.get_response()["parameters"]["sequence_state"])

    sid = {"v2-http": 4100, "grpc": 4200}[transport] + MODELS.index(model) * 10
    try:
        got, token = [], ""
        for t in range(len(graphs)):
            resumed = t == half
            result = client.infer(
                model,
                _tensors(graphs[t], module),
                sequence_id=sid,
                sequence_start=t == 0 or resumed,
                sequence_end=t == len(graphs) - 1,
                parameters={"sequence_state": token} if resumed else None,
            )
            got.append({h: result.as_numpy(HEADS[h])[0] for h in classes})
            token = token_of(result)
            assert token
        assert max_difference(got, expected[model][2]) <= 1e-5
        with pytest.raises(InferenceServerException, match="state token does not verify"):
            client.infer(
                model,
                _tensors(graphs[0], module),
                sequence_id=sid,
                sequence_start=True,
                parameters={"sequence_state": token[:-4]},
            )
        with pytest.raises(InferenceServerException, match="belongs to sequence"):
            client.infer(
                model,
                _tensors(graphs[0], module),
                sequence_id=sid + 5,
                sequence_start=True,
                parameters={"sequence_state": token},
            )
    finally:
        client.close()
    if transport == "v2-http":  # the error names the parameter
        inputs = [
            {
                "name": n,
                "shape": list(a.shape),
                "datatype": "FP32" if n == "x" else "INT64",
                "data": a.ravel().tolist(),
            }
            for n, a in graphs[0].feeds().items()
        ]
        parameters = {"sequence_id": sid + 6, "sequence_start": True, "sequence_state": "x"}
        refused = httpx.post(
            f"{server.url}/v2/models/{model}/infer",
            json={"inputs": inputs, "parameters": parameters},
        )
        assert refused.status_code == 422
        assert error_of(refused)["field"] == "parameters.sequence_state"


def _state_kept(answer: Answer, want: Answer) -> None:
    assert max_difference([answer], [want]) <= 1e-5


def test_bad_input_over_rest(
    http: httpx.Client,
    demos: list[Sequence],
    models: dict[str, dict[str, Any]],
    expected: dict[str, list[list[Answer]]],
) -> None:
    frames, classes, want = (
        keyframes_of(demos[0]),
        models["maniac"]["classes"],
        expected["maniac"][0],
    )
    url = "/v1/models/maniac/sequences/bad-rest"
    token = http.post(url, json={"keyframes": [frames[0]], "start": True}).json()["state"]
    dog = {"nodes": [{"id": 1, "label": "Dog"}], "edges": []}
    cases = [
        (
            http.post(
                url, content=b'{"keyframes": [', headers={"content-type": "application/json"}
            ),
            422,
            "invalid_request",
            "body",
        ),
        (
            http.post(url, json={"keyframes": [dog]}),
            422,
            "invalid_graph",
            "keyframes[0].nodes[0].label",
        ),
        (
            http.post(url, json={"keyframes": [frames[1]], "state": token}),
            422,
            "invalid_request",
            "state",
        ),
        (
            http.post(
                "/v1/models/msrc9/sequences/x",
                json={"keyframes": [frames[1]], "start": True, "state": token},
            ),
            422,
            "invalid_state",
            "state",
        ),
        (
            http.post(
                f"/v1/models/maniac/sequences/{'q' * 10_240}", json={"keyframes": [frames[1]]}
            ),
            422,
            "invalid_request",
            "sequence_id",
        ),
    ]
    for response, status, code, field in cases:
        assert response.status_code == status, response.text
        detail = error_of(response)
        assert (detail["code"], detail["field"]) == (code, field), detail
    assert "made by model 'maniac'" in cases[3][0].text
    reply = http.post(url, json={"keyframes": [frames[1]], "end": True}).json()
    assert reply["step"] == 2 and reply["ended"]  # nothing bad was kept
    _state_kept(probabilities(reply, classes), want[1])
    after = http.post(url, json={"keyframes": [frames[2]]})
    assert after.status_code == 409 and "(ended)" in error_of(after)["message"]
    assert http.delete(url).status_code == 409


def test_bad_input_over_the_websocket(
    server: Server,
    demos: list[Sequence],
    models: dict[str, dict[str, Any]],
    expected: dict[str, list[list[Answer]]],
) -> None:
    frames, classes, want = (
        keyframes_of(demos[0]),
        models["maniac"]["classes"],
        expected["maniac"][0],
    )
    other = httpx.post(  # a token of another model (the temporal one reads MANIAC too)
        f"{server.url}/v1/models/temporal/sequences/other",
        json={"keyframes": [frames[0]], "start": True},
    ).json()["state"]
    url = f"{server.url.replace('http://', 'ws://')}/v1/models/maniac/stream"
    with connect(url, additional_headers={"X-Request-ID": "ws-bad-input-1"}) as ws:
        assert ws.response is not None
        assert ws.response.headers["x-request-id"] == "ws-bad-input-1"
        ws.send(json.dumps(frames[0]))
        assert json.loads(ws.recv(timeout=30))["step"] == 1
        bad = [
            ("{not json", "invalid_request", "message"),
            (
                json.dumps({"nodes": [{"id": 1, "label": "Dog"}]}),
                "invalid_graph",
                "keyframes[0].nodes[0].label",
            ),
            (json.dumps({"nodes": [], "edges": [], "colour": 1}), "invalid_request", "colour"),
            (json.dumps({"control": "rewind"}), "invalid_request", "control"),
            (json.dumps({"control": "resume", "state": "x.y"}), "invalid_state", "state"),
            (json.dumps({"control": "resume", "state": other}), "invalid_state", "state"),
        ]
        for text, code, field in bad:
            ws.send(text)
            reply = json.loads(ws.recv(timeout=30))
            assert set(reply) == {"error", "detail"}, reply
            assert (reply["detail"]["code"], reply["detail"]["field"]) == (code, field), reply
            assert reply["detail"]["request_id"] == "ws-bad-input-1"
        ws.send(json.dumps(frames[1]))  # the connection stayed open and kept its state
        reply = json.loads(ws.recv(timeout=30))
        assert reply["step"] == 2
        _state_kept(probabilities(reply, classes), want[1])
        ws.send(json.dumps({"control": "end"}))
        assert json.loads(ws.recv(timeout=30))["ended"] is True
        ws.send(json.dumps(frames[2]))
        reply = json.loads(ws.recv(timeout=30))
        assert reply["detail"]["code"] == "sequence_unknown" and "(ended)" in reply["error"]
    lines = server.wait_for_log(
        lambda ln: ln.get("method") == "WEBSOCKET" and ln.get("request_id") == "ws-bad-input-1", 10
    )
    assert lines["model"] == "maniac"
    metrics = httpx.get(f"{server.url}/metrics").text
    assert 'outcome="invalid_graph",transport="websocket"' in metrics


def test_bad_input_over_v2_rest(
    http: httpx.Client, demos: list[Sequence], models: dict[str, dict[str, Any]]
) -> None:
    graph = windows(demos[0], models["maniac"]["spec"])[0]

    def body(parameters: dict[str, Any], edge_type: list[int] | None = None) -> dict[str, Any]:
        feeds = graph.feeds()
        inputs = [
            {
                "name": n,
                "shape": list(a.shape),
                "datatype": "FP32" if n == "x" else "INT64",
                "data": a.ravel().tolist(),
            }
            for n, a in feeds.items()
        ]
        if edge_type is not None:
            inputs[2]["data"] = edge_type
        return {"inputs": inputs, "parameters": parameters}

    url = "/v2/models/maniac/infer"
    assert http.post(url, json=body({"sequence_id": 77, "sequence_start": True})).status_code == 200
    wrong_type = [99] * graph.edge_type.shape[0]
    cases = [
        (http.post(url, content=b"{", headers={"content-type": "application/json"}), 422, "body"),
        (http.post(url, json=body({"sequence_id": 77}, wrong_type)), 422, "inputs[2].data"),
        (http.post(url, json=body({"sequence_id": "z" * 10_240})), 422, "parameters.sequence_id"),
        (
            http.post(url, json=body({"sequence_id": 77, "sequence_end": "yes"})),
            422,
            "parameters.sequence_end",
        ),
        (http.post(url, json=body({"sequence_id": 78})), 409, "sequence_id"),
    ]
    for response, status, field in cases:
        assert response.status_code == status, response.text
        assert error_of(response)["field"] == field
    assert http.post(url, json=body({"sequence_id": 77, "sequence_end": True})).status_code == 200
    after = http.post(url, json=body({"sequence_id": 77}))
    assert after.status_code == 409 and "(ended)" in error_of(after)["message"]
    assert "sequence" in http.get("/v2").json()["extensions"]


def test_bad_input_over_grpc(
    server: Server, demos: list[Sequence], models: dict[str, dict[str, Any]]
) -> None:
    """Status codes naming the problem; tritonclient.grpc and this service's own
    protobuf module live in one process (the descriptors are in a private pool)."""
    address = grpc_address(server)
    graph = windows(demos[0], models["maniac"]["spec"])[0]
    client = triton_grpc.InferenceServerClient(address)
    try:
        assert client.is_server_live() and client.is_server_ready()
        assert client.is_model_ready("maniac")
        assert "sequence" in client.get_server_metadata().extensions
        metadata = client.get_model_metadata("maniac")
        assert [i.name for i in metadata.inputs] == ["x", "edge_index", "edge_type", "graph_sizes"]
        client.infer("maniac", _tensors(graph, triton_grpc), sequence_id=5, sequence_start=True)
        failures = []
        for call in (
            lambda: client.infer("maniac", _tensors(graph, triton_grpc), sequence_id=6),
            lambda: client.infer("maniac", _tensors(graph, triton_grpc), sequence_id="y" * 10_240),
            lambda: client.infer("nobody", _tensors(graph, triton_grpc)),
        ):
            with pytest.raises(InferenceServerException) as caught:
                call()
            failures.append((caught.value.status(), caught.value.message()))
        assert (
            failures[0][0] == "StatusCode.FAILED_PRECONDITION" and "never started" in failures[0][1]
        )
        assert failures[1][0] == "StatusCode.INVALID_ARGUMENT" and "sequence_id" in failures[1][1]
        assert failures[2][0] == "StatusCode.NOT_FOUND" and "nobody" in failures[2][1]
        tensors = _tensors(graph, triton_grpc)
        tensors[2].set_data_from_numpy(np.full_like(graph.edge_type, 99))
        with pytest.raises(InferenceServerException, match="edge_type"):
            client.infer("maniac", tensors, sequence_id=5)
        client.infer("maniac", _tensors(graph, triton_grpc), sequence_id=5, sequence_end=True)
        with pytest.raises(InferenceServerException, match=r"\(ended\)"):
            client.infer("maniac", _tensors(graph, triton_grpc), sequence_id=5)
    finally:
        client.close()
    with grpc.insecure_channel(address) as channel:
        infer = channel.unary_unary("/inference.GRPCInferenceService/ModelInfer")
        with pytest.raises(grpc.RpcError) as caught:
            infer(b"\xff\xff\xff", metadata=[("x-request-id", "grpc-bad-1")])
        assert caught.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert "malformed protobuf ModelInferRequest" in caught.value.details()
        # With the status, as trailing metadata: no operation of its own before the answer.
        assert ("x-request-id", "grpc-bad-1") in caught.value.trailing_metadata()
        ready = channel.unary_unary("/inference.GRPCInferenceService/ServerReady")
        _, call = ready.with_call(b"", metadata=[("x-request-id", "grpc-ok-1")])
        assert ("x-request-id", "grpc-ok-1") in call.trailing_metadata()
        ours = pb.ModelInferRequest(model_name="maniac")
        with pytest.raises(grpc.RpcError) as caught:
            infer(ours.SerializeToString())
        assert caught.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    line = server.wait_for_log(lambda ln: ln.get("request_id") == "grpc-bad-1", 10)
    assert line["status"] == "INVALID_ARGUMENT"
    assert 'transport="grpc"' in httpx.get(f"{server.url}/metrics").text


def test_the_client_predicts_streams_and_resumes_by_itself(
    server: Server,
    demos: list[Sequence],
    models: dict[str, dict[str, Any]],
    expected: dict[str, list[list[Answer]]],
) -> None:
    """``gnet_client``: predict, stream, and the two ways a stream resumes without the
    caller's help — ``sequence_unknown`` on a live connection (here the sequence was
    ended under it), and a lost connection (re-made, then resumed from the token)."""
    import asyncio

    from gnet_client import AsyncClient, Client, ServiceError

    demo, classes, want = demos[0], models["maniac"]["classes"], expected["maniac"][0]
    frames = demo.keyframes
    with Client(server.url) as client:
        first = client.predict(Sequence(keyframes=frames[:5]), model="maniac")
        assert max_difference([_heads(first, classes)], want[4:5]) <= 1e-5
        with pytest.raises(ServiceError) as caught:
            client.predict({"keyframes": []}, model="maniac")
        assert caught.value.status == 422 and caught.value.field == "keyframes"
        got = []
        with client.stream("maniac") as stream:
            for t, answer in enumerate(stream.feed(frames)):
                got.append(_heads(answer, classes))
                assert stream._ws is not None
                if t == 9:  # the server forgets the sequence; the connection stays
                    stream._ws.send(json.dumps({"control": "end"}))
                    stream._ws.recv(timeout=30)
                if t == 19:  # the connection goes away (the server ends the sequence)
                    stream._ws.close()
            assert stream.resumes == 2
        assert max_difference(got, want) <= 1e-5

    async def streamed() -> list[Answer]:
        async with AsyncClient(server.url) as client, client.stream("maniac") as stream:
            return [_heads(a, classes) async for a in stream.feed(frames)]

    assert max_difference(asyncio.run(streamed()), want) <= 1e-5


def _heads(answer: Any, classes: dict[str, list[str]]) -> Answer:
    return {
        head: np.array([getattr(answer, head).probabilities[c] for c in names])
        for head, names in classes.items()
    }
