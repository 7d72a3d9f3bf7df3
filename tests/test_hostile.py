"""Hostile and heavy clients against a real ``gnet serve`` (issue 18): each attack with a
bounded count and time, beside a ``/healthz`` prober and a well-behaved client
(:func:`tests.hostile_support.beside`). In each the attacker gets a 4xx, 429 or 503 that
names the limit, never a 500; ``/healthz`` answers within 1 s throughout; the
well-behaved client's every answer is right; the server's RSS stays under
``RSS_BOUND_MB``.

The server has API keys (an attacker with small quotas, two well-behaved callers);
``GNET_MAX_STATE_TOKEN_BYTES=4096`` so that a dense sequence meets the token limit at its
second step, request limits of 8,192 edges and 12,000 nodes + edges (the defaults can
only be reached by v2 binary bodies: a JSON edge is ~56 bytes, the body limit 1 MiB) and
in-flight limits of 12 (4 a caller) so that a flood is shed within a few requests; the
defaults otherwise. Ownership is checked on all four transports.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import pytest
import tritonclient.grpc as triton_grpc
import tritonclient.http as triton_http
from tritonclient.utils import InferenceServerException
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from model_store import ModelStore
from scene_graph import InputSpec, Sequence
from tests.hostile_support import (
    ATTACKER,
    NEIGHBOUR,
    OTHER,
    RSS_BOUND_MB,
    beside,
    dense_keyframe,
    refusal,
    rss_mb,
    write_keys,
)
from tests.sequence_transports import _tensors, windows
from tests.service_fixtures import Server, error_of, trained_store

__all__ = ["trained_store"]

pytestmark = pytest.mark.slow

KEY = "hostile-test-sequence-key-0123456789"
A = {"X-API-Key": ATTACKER}
N = {"X-API-Key": NEIGHBOUR}
O = {"X-API-Key": OTHER}  # noqa: E741


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_keys(tmp_path_factory.mktemp("hostile") / "keys.json")


@pytest.fixture(scope="module")
def server(trained_store: Path, keys: Path) -> Iterator[Server]:
    started = Server(
        trained_store,
        models="maniac",
        sequence_key=KEY,
        api_keys_file=str(keys),
        max_state_token_bytes="4096",
        max_request_edges="8192",
        max_request_work="12000",
        max_inflight="12",
        caller_max_inflight="4",
    )
    try:
        yield started
    finally:
        started.stop()


@pytest.fixture(scope="module")
def frames(data_root: Path) -> list[dict[str, Any]]:
    from training.data.maniac import load_maniac

    demo = load_maniac(data_root)["test"][0].sequence
    return list(demo.model_dump(mode="json")["keyframes"])


@pytest.fixture(scope="module")
def spec(trained_store: Path) -> InputSpec:
    return InputSpec(**ModelStore(trained_store).load("maniac").manifest.input_spec)


@pytest.fixture(scope="module")
def calm(server: Server, frames: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The well-behaved client's request, and its answer before any attack."""
    body = {"keyframes": frames[:6]}
    response = httpx.post(f"{server.url}/v1/models/maniac/predict", json=body, headers=N)
    assert response.status_code == 200, response.text
    return body, response.json()


def url(server: Server, path: str) -> str:
    return f"{server.url}{path}"


def ws_url(server: Server, path: str = "/v1/models/maniac/stream") -> str:
    return server.url.replace("http://", "ws://") + path


def grpc_address(server: Server) -> str:
    line = server.wait_for_log(lambda line: line.get("event") == "listening", 5)
    return f"127.0.0.1:{line['grpc_port']}"


# -- 1, 2: cost limits ------------------------------------------------------------------


def test_dense_graphs_are_refused_by_their_limits(
    server: Server,
    frames: list[dict[str, Any]],
    spec: InputSpec,
    calm: tuple[dict[str, Any], dict[str, Any]],
) -> None:
    """The issue's bodies (200 nodes and 19,000 edges a keyframe; 256 nodes and 20,000
    edges) and their cousins at each limit, over /v1, v2 REST and gRPC: 413 or 422
    ``limit_exceeded`` naming the setting."""
    real = frames[0]
    predict = url(server, "/v1/models/maniac/predict")
    step = url(server, "/v1/models/maniac/sequences/dense")
    bare = {**real, "nodes": [{"id": n["id"], "label": n["label"]} for n in real["nodes"]]}
    with beside(server, *calm), httpx.Client(headers=A, timeout=60) as client:
        for nodes, edges in ((200, 19_000), (256, 20_000)):
            huge = dense_keyframe(bare, nodes, edges)
            for target, start in ((predict, None), (step, True)):
                body = {"keyframes": [huge]} | ({"start": start} if start else {})
                detail = refusal(client.post(target, json=body), (413, 422), "GNET_MAX_")
                assert detail["code"] in ("limit_exceeded", "body_too_large"), detail
        over = {"keyframes": [dense_keyframe(real, 40, 1025)]}
        detail = refusal(client.post(predict, json=over), (422,), "GNET_MAX_EDGES = 1024")
        assert detail["field"] == "keyframes[0].edges"
        many = {"keyframes": [dense_keyframe(real, 30, 800)] * 11}  # 8,800 edges
        detail = refusal(client.post(predict, json=many), (422,), "GNET_MAX_REQUEST_EDGES")
        assert detail["field"] == "keyframes"
        batch = {"instances": [{"keyframes": [dense_keyframe(real, 40, 1000)] * 3}] * 3}
        detail = refusal(client.post(f"{predict}/batch", json=batch), (422,), "REQUEST_EDGES")
        assert detail["field"] == "instances"
        crowd = {"keyframes": [dense_keyframe(bare, 256, 0)] * 50}  # 12,800 nodes
        refusal(client.post(predict, json=crowd), (422,), "GNET_MAX_REQUEST_WORK = 12000")
        with connect(ws_url(server), additional_headers=A) as ws:  # the WebSocket alike
            ws.send(json.dumps(dense_keyframe(real, 40, 1025)))
            reply = json.loads(ws.recv(timeout=30))
            assert reply["detail"]["code"] == "limit_exceeded", reply
            assert reply["detail"]["field"] == "keyframes[0].edges"
            ws.send(json.dumps(real))  # and the stream carries on
            assert json.loads(ws.recv(timeout=30))["step"] == 1
        # v2 tensors: one graph of 9,000 edges, as raw bytes (0.2 MB)
        graph = windows(Sequence.model_validate({"keyframes": frames[:1]}), spec)[0]
        nodes = graph.x.shape[0]
        edge_index = np.zeros((2, 9000), dtype=np.int64)
        edge_index[1] = np.arange(9000) % nodes
        tensors = {
            "x": graph.x,
            "edge_index": edge_index,
            "edge_type": np.zeros(9000, dtype=np.int64),
            "graph_sizes": np.array([nodes], dtype=np.int64),
        }
        http = triton_http.InferenceServerClient(server.url.removeprefix("http://"))
        rpc = triton_grpc.InferenceServerClient(grpc_address(server))
        try:
            for client_, module in ((http, triton_http), (rpc, triton_grpc)):
                inputs = []
                for name, array in tensors.items():
                    kind = "FP32" if array.dtype == np.float32 else "INT64"
                    tensor = module.InferInput(name, list(array.shape), kind)
                    tensor.set_data_from_numpy(array)
                    inputs.append(tensor)
                with pytest.raises(InferenceServerException, match="GNET_MAX_REQUEST_EDGES"):
                    client_.infer("maniac", inputs, headers={"x-api-key": ATTACKER})
        finally:
            http.close()
            rpc.close()


def test_dense_sequences_meet_the_memory_quota_and_the_token_limit(
    server: Server, frames: list[dict[str, Any]], calm: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    """Sequences of the densest keyframes allowed: a step whose state token would pass
    GNET_MAX_STATE_TOKEN_BYTES is refused (the sequence unchanged, its last token resumes);
    the attacker's sequences stop at its memory quota (429), others still start."""
    dense = dense_keyframe(frames[0], 40, 600)
    with beside(server, *calm), httpx.Client(headers=A, timeout=60) as client:
        base = url(server, "/v1/models/maniac/sequences")
        first = client.post(f"{base}/t-0", json={"keyframes": [dense], "start": True})
        assert first.status_code == 200, first.text
        second = {"keyframes": [dense_keyframe(frames[1], 40, 600)]}
        refusal(client.post(f"{base}/t-0", json=second), (422,), "GNET_MAX_STATE_TOKEN_BYTES")
        carry_on = client.post(f"{base}/t-0", json={"keyframes": [frames[1]]})
        assert carry_on.status_code == 200 and carry_on.json()["step"] == 2, carry_on.text
        token = first.json()["state"]
        again = {"keyframes": [frames[1]], "start": True, "state": token}
        resumed = client.post(f"{base}/t-0", json=again)
        assert resumed.status_code == 200 and resumed.json()["step"] == 2, resumed.text
        assert client.delete(f"{base}/t-0").status_code == 200
        refused = None
        for i in range(40):  # each holds ~330 KB: the 4 MB quota stops them after ~12
            response = client.post(f"{base}/m-{i}", json={"keyframes": [dense], "start": True})
            if response.status_code != 200:
                refused = response
                break
        assert refused is not None, "the memory quota never refused"
        detail = refusal(refused, (429,), "GNET_CALLER_SEQUENCE_MEMORY_MB")
        assert refused.headers["retry-after"]
        assert detail["code"] == "too_many_sequences"
        other = httpx.post(f"{base}/m-0", json={"keyframes": [dense], "start": True}, headers=O)
        assert other.status_code == 200, other.text
        for i in range(40):
            client.delete(f"{base}/m-{i}")


def test_one_caller_at_its_sequence_quota_leaves_the_others_served(
    server: Server, frames: list[dict[str, Any]], calm: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    base = url(server, "/v1/models/maniac/sequences")
    with beside(server, *calm), httpx.Client(headers=A, timeout=60) as client:
        statuses = [
            client.post(f"{base}/q-{i}", json={"keyframes": [frames[0]], "start": True})
            for i in range(30)
        ]
        assert [r.status_code for r in statuses[:20]] == [200] * 20
        refusal(statuses[25], (429,), "GNET_CALLER_MAX_SEQUENCES = 20")
        for i in range(5):  # another caller starts as many as it likes
            body = {"keyframes": [frames[0]], "start": True}
            r = httpx.post(f"{base}/q-{i}", json=body, headers=O)
            assert r.status_code == 200 and r.json()["step"] == 1, r.text
        for i in range(20):
            assert client.delete(f"{base}/q-{i}").status_code == 200


def test_a_flood_is_shed_with_503_and_the_neighbour_still_served(
    server: Server, frames: list[dict[str, Any]], calm: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    """64 concurrent requests of the heaviest work allowed, from one caller: past its 4
    in flight they are shed with 503 + Retry-After naming the limit; none is a 500."""
    heavy = {"keyframes": [dense_keyframe(frames[0], 30, 700)] * 4 + frames[:20]}
    predict = url(server, "/v1/models/maniac/predict")

    def send(_: int) -> httpx.Response:
        return httpx.post(predict, json=heavy, headers=A, timeout=60)

    with beside(server, *calm), ThreadPoolExecutor(16) as pool:
        responses = list(pool.map(send, range(64)))
    statuses = {r.status_code for r in responses}
    assert statuses <= {200, 503}, statuses
    shed = [r for r in responses if r.status_code == 503]
    assert shed, "nothing was shed"
    for response in shed[:5]:
        assert response.headers["retry-after"] == "1"
        assert "MAX_INFLIGHT" in error_of(response)["message"]


# -- 7, 8: parsing, headers, WebSocket ----------------------------------------------------


def test_deep_nesting_is_a_422_on_every_transport(
    server: Server, calm: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    deep = "[" * 200_000
    with beside(server, *calm), httpx.Client(headers=A, timeout=60) as client:
        for path in ("/v2/models/maniac/infer", "/v1/models/maniac/predict"):
            response = client.post(
                url(server, path),
                content=deep.encode(),
                headers={"content-type": "application/json"},
            )
            assert response.status_code == 422, response.text
            assert error_of(response)["field"] == "body"
        v2 = client.post(url(server, "/v2/models/maniac/infer"), content=deep.encode())
        assert "GNET_MAX_JSON_DEPTH" in error_of(v2)["message"]
        with connect(ws_url(server), additional_headers=A) as ws:
            ws.send(deep)
            reply = json.loads(ws.recv(timeout=30))
            assert reply["detail"]["code"] == "limit_exceeded", reply
            assert "GNET_MAX_JSON_DEPTH" in reply["error"]
            ws.send(json.dumps({"control": "rewind"}))  # the connection is still open
            assert json.loads(ws.recv(timeout=30))["detail"]["field"] == "control"
    # gRPC: protobuf has no free nesting (its parser stops at depth 100): a malformed message
    with grpc.insecure_channel(grpc_address(server)) as channel:
        infer = channel.unary_unary("/inference.GRPCInferenceService/ModelInfer")
        with pytest.raises(grpc.RpcError) as caught:
            infer(b"\x0a\xff\xff\xff\x0f" + b"\x00" * 100, metadata=[("x-api-key", ATTACKER)])
        assert caught.value.code() == grpc.StatusCode.INVALID_ARGUMENT


def test_a_huge_header_is_refused(server: Server) -> None:
    """uvicorn's httptools parser has no header cap of its own: the app's is 431."""
    for size in (20_000, 200_000):
        response = httpx.get(url(server, "/v1/models"), headers={"X-Padding": "p" * size})
        assert response.status_code == 431, response.status_code
        assert "GNET_MAX_HEADER_BYTES = 16384" in error_of(response)["message"]
    assert httpx.get(url(server, "/v1/models"), headers={"X-Padding": "p" * 8000}).is_success


def test_a_websocket_that_never_reads_is_slowed_not_queued(
    server: Server, frames: list[dict[str, Any]], calm: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    """1,000 keyframes sent without reading a reply, for at most 5 s: the server reads at
    most GNET_WS_MAX_QUEUE ahead, TCP slows the sender; the server's memory stays bounded
    and it stays live. (Another caller than the quota test's, whose slots this one holds
    until the server has drained it.)"""
    sent = [0]
    message = json.dumps(frames[0])
    with beside(server, *calm):
        before = rss_mb(server)
        with connect(ws_url(server), additional_headers=O, close_timeout=1) as ws:

            def flood() -> None:
                try:
                    for _ in range(1000):
                        ws.send(message)
                        sent[0] += 1
                except ConnectionClosed:
                    pass

            sender = threading.Thread(target=flood, daemon=True)
            sender.start()
            sender.join(timeout=5)
            grown = rss_mb(server) - before
            assert grown < 200, f"RSS grew {grown:.0f} MB"
            ws.recv(timeout=30)  # it answered what it read
    assert sent[0] > 0


def test_websocket_quota_and_origin(
    server: Server, calm: tuple[dict[str, Any], dict[str, Any]]
) -> None:
    with beside(server, *calm):
        with contextlib.ExitStack() as stack:
            for _ in range(3):  # the attacker's quota of three, held
                stack.enter_context(connect(ws_url(server), additional_headers=A))
            with connect(ws_url(server), additional_headers=A) as extra:
                with pytest.raises(ConnectionClosed) as caught:
                    extra.recv(timeout=10)
                assert caught.value.rcvd is not None and caught.value.rcvd.code == 1008
                assert "GNET_CALLER_MAX_WEBSOCKETS" in caught.value.rcvd.reason
            with connect(ws_url(server), additional_headers=O) as fine:  # another caller
                fine.send(json.dumps({"control": "rewind"}))
                assert "detail" in json.loads(fine.recv(timeout=10))
        evil = {**O, "Origin": "http://evil.example"}
        with connect(ws_url(server), additional_headers=evil) as ws:
            with pytest.raises(ConnectionClosed) as caught:
                ws.recv(timeout=10)
            assert caught.value.rcvd is not None and caught.value.rcvd.code == 1008
            assert "origin" in caught.value.rcvd.reason
        own = {**O, "Origin": server.url}  # the demo page's own host
        with connect(ws_url(server), additional_headers=own) as ws:
            ws.send(json.dumps({"control": "rewind"}))
            assert "detail" in json.loads(ws.recv(timeout=10))
        with connect(ws_url(server)) as ws:  # keys are on: no key, no stream
            with pytest.raises(ConnectionClosed) as caught:
                ws.recv(timeout=10)
            assert caught.value.rcvd is not None and "X-Api-Key" in caught.value.rcvd.reason


# -- 3: sequences belong to their caller, on every transport ------------------------------


def test_sequences_belong_to_their_caller_over_rest_and_grpc(
    server: Server, frames: list[dict[str, Any]], spec: InputSpec
) -> None:
    """The issue's attack: another caller steps, reads, DELETEs a sequence, and ends it by
    gRPC ``sequence_id=42, sequence_end``: none of it reaches the owner's sequence."""
    base = url(server, "/v1/models/maniac/sequences/42")
    owner = httpx.post(base, json={"keyframes": [frames[0]], "start": True}, headers=N)
    assert owner.status_code == 200
    token = owner.json()["state"]
    step = httpx.post(base, json={"keyframes": [frames[1]]}, headers=A)
    assert step.status_code == 409 and "never started" in error_of(step)["message"]
    assert httpx.delete(base, headers=A).status_code == 409
    steal = {"keyframes": [frames[1]], "start": True, "state": token}
    stolen = httpx.post(base, json=steal, headers=A)
    assert stolen.status_code == 422 and "another caller" in error_of(stolen)["message"]
    assert error_of(stolen)["field"] == "state"
    assert b"Knife" not in token.encode() and "Hand" not in token  # encrypted
    unkeyed = httpx.post(base, json={"keyframes": [frames[1]]})
    assert unkeyed.status_code == 401 and error_of(unkeyed)["field"] == "x-api-key"
    bad_key = httpx.post(base, json={"keyframes": [frames[1]]}, headers={"X-API-Key": "x" * 30})
    assert bad_key.status_code == 401
    client = triton_grpc.InferenceServerClient(grpc_address(server))
    graph = windows(Sequence.model_validate({"keyframes": frames[:2]}), spec)[-1]
    try:
        with pytest.raises(InferenceServerException, match="never started"):
            client.infer(
                "maniac",
                _tensors(graph, triton_grpc),
                sequence_id=42,
                sequence_end=True,
                headers={"x-api-key": ATTACKER},
            )
        with pytest.raises(InferenceServerException) as caught:
            client.infer("maniac", _tensors(graph, triton_grpc))  # no key
        assert caught.value.status() == "StatusCode.UNAUTHENTICATED"
        # The owner's gRPC id 42 is its REST "42": the same caller, the same sequence.
        owner_key = {"x-api-key": NEIGHBOUR}
        mine = client.infer(
            "maniac", _tensors(graph, triton_grpc), sequence_id=42, headers=owner_key
        )
        assert mine.as_numpy("recognition_probs").shape[0] == 1
    finally:
        client.close()
    after = httpx.post(base, json={"keyframes": [frames[2]], "end": True}, headers=N)
    assert after.status_code == 200 and after.json()["step"] == 3, after.text


def test_sequences_belong_to_their_caller_over_v2_rest_and_the_websocket(
    server: Server, frames: list[dict[str, Any]], spec: InputSpec
) -> None:
    graphs = windows(Sequence.model_validate({"keyframes": frames[:3]}), spec)
    client = triton_http.InferenceServerClient(server.url.removeprefix("http://"))
    try:
        client.infer("maniac", _tensors(graphs[0], triton_http), sequence_id=77,
                     sequence_start=True, headers=dict(N))  # fmt: skip
        for kwargs in ({}, {"sequence_end": True}):
            with pytest.raises(InferenceServerException, match="never started"):
                client.infer("maniac", _tensors(graphs[1], triton_http), sequence_id=77,
                             headers=dict(A), **kwargs)  # fmt: skip
        answer = client.infer("maniac", _tensors(graphs[1], triton_http), sequence_id=77,
                              sequence_end=True, headers=dict(N))  # fmt: skip
        token = answer.get_response()["parameters"]["sequence_state"]
    finally:
        client.close()
    with connect(ws_url(server), additional_headers=A) as ws:
        ws.send(json.dumps({"control": "resume", "state": token}))
        reply = json.loads(ws.recv(timeout=30))
        assert reply["detail"]["code"] == "invalid_state" and "another caller" in reply["error"]
    with connect(ws_url(server), additional_headers=N) as ws:  # its owner resumes it
        ws.send(json.dumps({"control": "resume", "state": token}))
        reply = json.loads(ws.recv(timeout=30))
        assert reply["step"] == 2 and reply["sequence_id"] == "77", reply
        ws.send(json.dumps(frames[2]))
        assert json.loads(ws.recv(timeout=30))["step"] == 3


# -- 4: tokens that always verify: 200 dense steps resume on a second process -------------


def test_a_dense_200_step_sequence_resumes_on_a_second_process(
    trained_store: Path, keys: Path, frames: list[dict[str, Any]]
) -> None:
    """200 steps of the densest keyframes a sequence may hold under the default limits
    (40 nodes, 600 ``touching`` edges, all kept), on server A; A stopped; server B (same
    key) resumes from the last token and answers as A's own continuation would have."""
    dense = [dense_keyframe(frames[t % len(frames)], 40, 600) for t in range(8)]
    settings = {"models": "maniac", "sequence_key": KEY, "api_keys_file": str(keys)}
    first = Server(trained_store, wait=True, **settings)
    try:
        path = f"{first.url}/v1/models/maniac/sequences/dense-200"
        token, started = "", time.monotonic()
        with httpx.Client(headers=N, timeout=60) as client:
            for t in range(200):
                body = {"keyframes": [dense[t % 8]], "start": t == 0}
                reply = client.post(path, json=body)
                assert reply.status_code == 200, reply.text
                token = reply.json()["state"]
            assert len(token) <= 256 << 10
            continued = client.post(path, json={"keyframes": [dense[0]]}).json()
        print(f"\n200 dense steps in {time.monotonic() - started:.1f} s, token {len(token)} B")
        assert rss_mb(first) < RSS_BOUND_MB
    finally:
        first.stop()
    second = Server(trained_store, wait=True, **settings)
    try:
        path = f"{second.url}/v1/models/maniac/sequences/dense-200"
        body = {"keyframes": [dense[0]], "start": True, "state": token}
        resumed = httpx.post(path, json=body, headers=N, timeout=60).json()
        assert resumed["step"] == 201 == continued["step"]
        for head in ("recognition", "prediction"):
            got, want = resumed[head]["probabilities"], continued[head]["probabilities"]
            np.testing.assert_allclose(list(got.values()), list(want.values()), atol=1e-6)
    finally:
        second.stop()


def test_connections_past_the_cap_are_refused_but_health_is_answered(
    trained_store: Path,
) -> None:
    """GNET_MAX_CONNECTIONS (service/connection_guard.py): with 4 idle keep-alive
    connections held open, a request on a 5th is a 503 naming the limit — except the health
    probes, answered on every connection (issue 27); once they close, it is served.
    (A server of its own: the cap is process-wide.)"""
    import socket

    capped = Server(trained_store, models="maniac", max_connections="4")
    try:
        host, port = capped.url.removeprefix("http://").split(":")
        held = []
        for _ in range(4):
            sock = socket.create_connection((host, int(port)), timeout=10)
            sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
            assert sock.recv(4096).startswith(b"HTTP/1.1 200")  # open, kept alive
            held.append(sock)
        refused = httpx.get(f"{capped.url}/v1/models", timeout=10)
        assert refused.status_code == 503, refused.text
        assert "GNET_MAX_CONNECTIONS = 4" in error_of(refused)["message"]
        for probe in ("/healthz", "/readyz", "/v2/health/live"):
            assert httpx.get(f"{capped.url}{probe}", timeout=10).status_code == 200
        for sock in held:
            sock.close()
        deadline = time.monotonic() + 30
        while httpx.get(f"{capped.url}/v1/models", timeout=10).status_code != 200:
            assert time.monotonic() < deadline, "the cap never let go"
            time.sleep(0.1)
    finally:
        capped.stop()
