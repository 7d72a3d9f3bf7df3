"""Hostile clients, second round (issue 27), against real ``gnet serve`` processes on
127.0.0.1 started and stopped by each test. Test names carry the issue's item numbers.

Connections and unfinished requests (1, 2, 3), unauthenticated version requests (4),
forged state (7), gRPC streams (8), the keys file and duplicated keys (6, 9). Every
answer looked at is checked for what it names; none is a 5xx.
"""

from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import grpc
import httpx
import pytest
import tritonclient.grpc as triton_grpc
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from model_store import ModelStore
from scene_graph import InputSpec, Sequence
from tests.hostile_support import ATTACKER, NEIGHBOUR, OTHER, rss_mb, write_keys
from tests.sequence_transports import _tensors, windows
from tests.service_fixtures import REPO, Server, error_of, gnet, trained_store

__all__ = ["trained_store"]

pytestmark = pytest.mark.slow

PROBE_TIMEOUT_S = 1.0  # what the Kubernetes probe allows by default
STREAM = "/inference.GRPCInferenceService/ModelStreamInfer"


def _address(server: Server) -> tuple[str, int]:
    host, port = server.url.removeprefix("http://").split(":")
    return host, int(port)


def _grpc_address(server: Server) -> str:
    line = server.wait_for_log(lambda line: line.get("event") == "listening", 5)
    return f"127.0.0.1:{line['grpc_port']}"


def _probes_answer(server: Server) -> None:
    """``/healthz`` and ``/readyz`` answer 200 on a fresh connection within a probe's 1 s."""
    for path in ("/healthz", "/readyz", "/healthz"):
        response = httpx.get(f"{server.url}{path}", timeout=PROBE_TIMEOUT_S)
        assert response.status_code == 200, (path, response.status_code, response.text[:200])


def _closed_by_server(sock: socket.socket, within_s: float = 30) -> bytes:
    """What the server sent before closing ``sock`` (it must close it within ``within_s``)."""
    sock.settimeout(within_s)
    received = b""
    while True:
        chunk = sock.recv(65536)
        if not chunk:
            return received
        received += chunk


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_keys(tmp_path_factory.mktemp("round2") / "keys.json")


@pytest.fixture(scope="module")
def frames(trained_store: Path) -> list[dict[str, Any]]:
    from training.data.maniac import load_maniac
    from training.paths import data_dir

    demo = load_maniac(data_dir())["test"][0].sequence
    return list(demo.model_dump(mode="json")["keyframes"])


# -- 1, 3: idle connections and unfinished headers ----------------------------------------


def test_1_and_3_idle_connections_and_unfinished_headers_leave_health_answering(
    trained_store: Path,
) -> None:
    """520 TCP connections that send nothing (past GNET_MAX_CONNECTIONS = 512), then 8 that
    send 16.6 MB of headers that never end: /healthz and /readyz answer 200 within 1 s
    throughout; other requests past the cap are a 503 naming it; the idle connections are
    closed at GNET_HEADER_TIMEOUT_S; each header block is a 431 and costs the server little."""
    server = Server(trained_store, models="maniac", header_timeout_s="3")
    idle: list[socket.socket] = []
    try:
        address = _address(server)
        for _ in range(520):
            idle.append(socket.create_connection(address, timeout=10))
        _probes_answer(server)
        over = httpx.get(f"{server.url}/v1/models", timeout=PROBE_TIMEOUT_S)
        assert over.status_code == 503, over.text
        assert "GNET_MAX_CONNECTIONS = 512" in over.json()["detail"]["message"]
        assert _closed_by_server(idle[0]) == b""  # nothing had come: closed without a word
        for sock in idle[1:]:
            assert _closed_by_server(sock) == b""
        assert httpx.get(f"{server.url}/v1/models", timeout=10).status_code == 200

        before = rss_mb(server)
        answers: list[bytes] = []

        def send_headers(sock: socket.socket) -> None:
            pad = b"X-Pad-%d: " + b"p" * 65_000 + b"\r\n"
            try:
                sock.sendall(b"GET /v1/models HTTP/1.1\r\nHost: x\r\n")
                for i in range(256):  # 16.6 MB, never the blank line that ends them
                    sock.sendall(pad % i)
            except OSError:
                pass  # the server closed it: what we want
            try:
                answers.append(_closed_by_server(sock))
            except OSError:  # reset: the server dropped what it would not read
                answers.append(b"")

        blocks = [socket.create_connection(address, timeout=30) for _ in range(8)]
        senders = [threading.Thread(target=send_headers, args=(s,)) for s in blocks]
        for sender in senders:
            sender.start()
        _probes_answer(server)
        for sender in senders:
            sender.join(timeout=60)
        grown = rss_mb(server) - before
        for sock in blocks:
            sock.close()
        assert len(answers) == 8
        for answer in answers:  # a reset may lose the answer, never turn it into another
            assert answer == b"" or answer.startswith(b"HTTP/1.1 431"), answer[:200]
            assert answer == b"" or b"GNET_MAX_HEADER_BYTES = 16384" in answer
        assert any(answer.startswith(b"HTTP/1.1 431") for answer in answers)
        assert grown < 20, f"RSS grew {grown:.0f} MB"
        _probes_answer(server)
    finally:
        for sock in idle:
            sock.close()
        server.stop()


# -- 2, 9: slow bodies, chunked bodies ------------------------------------------------------


def test_2_slow_bodies_of_two_callers_leave_a_third_served(
    trained_store: Path, keys: Path, frames: list[dict[str, Any]]
) -> None:
    """Two callers each send 16 ``POST /predict`` with Content-Length: 1000 and 15 bytes,
    then stop (32 = GNET_MAX_INFLIGHT): a third caller's /predict and gRPC ModelInfer are
    answered, since a place is taken only once a body is complete; the slow bodies are
    answered 408 once GNET_BODY_TIMEOUT_S has passed below GNET_BODY_MIN_BYTES_PER_S."""
    server = Server(
        trained_store,
        models="maniac",
        api_keys_file=str(keys),
        body_timeout_s="2",
        body_min_bytes_per_s="1000",
    )
    slow: list[socket.socket] = []
    try:
        address = _address(server)
        for key in (ATTACKER, NEIGHBOUR):
            for _ in range(16):
                sock = socket.create_connection(address, timeout=30)
                sock.sendall(
                    b"POST /v1/models/maniac/predict HTTP/1.1\r\nHost: x\r\n"
                    b"content-type: application/json\r\ncontent-length: 1000\r\n"
                    + f"x-api-key: {key}\r\n\r\n".encode()
                    + b'{"keyframes": ['
                )
                slow.append(sock)
        time.sleep(0.5)  # let the server read them all (they wait for the rest)
        body = {"keyframes": frames[:6]}
        third = httpx.post(
            f"{server.url}/v1/models/maniac/predict",
            json=body,
            headers={"X-API-Key": OTHER},
            timeout=30,
        )
        assert third.status_code == 200, third.text
        assert third.json()["recognition"]["label"]
        spec = InputSpec(**ModelStore(trained_store).load("maniac").manifest.input_spec)
        graph = windows(Sequence.model_validate(body), spec)[-1]
        rpc = triton_grpc.InferenceServerClient(_grpc_address(server))
        try:
            answer = rpc.infer("maniac", _tensors(graph, triton_grpc), headers={"x-api-key": OTHER})
            assert answer.as_numpy("recognition_probs").shape[0] == 1
        finally:
            rpc.close()
        for sock in slow:
            answer = _closed_by_server(sock)
            assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
            assert b"GNET_BODY_MIN_BYTES_PER_S" in answer
    finally:
        for sock in slow:
            sock.close()
        server.stop()


def test_9_chunked_bodies_are_charged_to_the_byte_rate(
    trained_store: Path, tmp_path: Path, frames: list[dict[str, Any]]
) -> None:
    """A body of no declared length is charged as it arrives: with 1,000 bytes a second
    (and a burst of one 1 MiB body), two chunked 600 KB bodies in a row: the second is a
    429 naming GNET_CALLER_BYTES_PER_S (before: never charged, both parsed)."""
    keys = tmp_path / "keys.json"
    clients = [{"client": "slow-rate", "key": ATTACKER, "bytes_per_s": 1000}]
    keys.write_text(json.dumps({"clients": clients}))
    server = Server(trained_store, models="maniac", api_keys_file=str(keys))
    try:
        text = json.dumps({"keyframes": frames[:6]})
        padded = (text[:-1] + " " * (600_000 - len(text)) + "}").encode()

        def chunks() -> Iterator[bytes]:
            for i in range(0, len(padded), 60_000):
                yield padded[i : i + 60_000]

        statuses = []
        for _ in range(2):
            response = httpx.post(
                f"{server.url}/v1/models/maniac/predict",
                content=chunks(),
                headers={"X-API-Key": ATTACKER, "content-type": "application/json"},
                timeout=30,
            )
            statuses.append(response.status_code)
        assert statuses[0] == 200, statuses
        assert statuses[1] == 429, statuses
        assert "GNET_CALLER_BYTES_PER_S" in error_of(response)["message"]
    finally:
        server.stop()


# -- 5: count before parsing ----------------------------------------------------------------


def _parsed(server: Server) -> float:
    metrics = httpx.get(f"{server.url}/metrics", timeout=10).text
    return sum(
        float(line.rsplit(" ", 1)[1])
        for line in metrics.splitlines()
        if line.startswith("gnet_bodies_parsed_total{")
    )


def test_5_a_body_of_empty_keyframes_is_refused_before_it_is_parsed(
    trained_store: Path, frames: list[dict[str, Any]]
) -> None:
    """1 MiB of empty keyframes (~350,000 objects), from four clients at once, eight times
    each: every one a 422 naming GNET_MAX_REQUEST_WORK, the full parse never ran
    (``gnet_bodies_parsed_total`` does not move), the server grows by under 20 MB, and
    /healthz answers within 1 s meanwhile."""
    server = Server(trained_store, models="maniac")
    try:
        one = b"{},"
        count = ((1 << 20) - 20) // len(one)
        body = b'{"keyframes":[' + one * (count - 1) + b"{}]}"
        assert len(body) <= 1 << 20
        calm = httpx.post(
            f"{server.url}/v1/models/maniac/predict", json={"keyframes": frames[:3]}, timeout=30
        )
        assert calm.status_code == 200, calm.text
        parsed, before = _parsed(server), rss_mb(server)

        def attack(_: int) -> list[httpx.Response]:
            with httpx.Client(timeout=60) as client:
                return [
                    client.post(
                        f"{server.url}/v1/models/maniac/predict",
                        content=body,
                        headers={"content-type": "application/json"},
                    )
                    for _ in range(8)
                ]

        with ThreadPoolExecutor(4) as pool:
            running = [pool.submit(attack, i) for i in range(4)]
            while not all(job.done() for job in running):
                _probes_answer(server)
            responses = [r for job in running for r in job.result()]
        assert len(responses) == 32
        for response in responses:
            assert response.status_code == 422, response.text[:300]
            detail = error_of(response)
            assert detail["code"] == "limit_exceeded" and detail["field"] == "body", detail
            assert "GNET_MAX_REQUEST_WORK" in detail["message"]
        assert _parsed(server) == parsed, "a refused body was parsed"
        grown = rss_mb(server) - before
        assert grown < 20, f"RSS grew {grown:.0f} MB"
    finally:
        server.stop()


@pytest.fixture(scope="module")
def chain_store(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    from training.data.maniac import ACTIONS, load_maniac
    from training.families.chain import CHAIN_DEFAULT, chain_spec, fit, publish_chain

    sequences = load_maniac(data_root)
    recipe = CHAIN_DEFAULT.with_overrides(trees=10)
    trained = fit(recipe, chain_spec(recipe), list(ACTIONS), sequences["training"], seed=0)
    store = ModelStore(tmp_path_factory.mktemp("chain-store"))
    report = tmp_path_factory.mktemp("chain-report")
    publish_chain(
        store, "chainm", trained, sequences, {"splits": {}}, data_root, report, alias="production"
    )
    return store.root


def test_5_a_chain_keyframe_costs_work_whatever_its_nodes(chain_store: Path) -> None:
    """A chain ``/predict/batch`` of 64 × 256 keyframes alternating ``{}`` and one node
    (8,192 nodes: a quarter of the old budget, ~3 s of steps) is a 422 naming
    GNET_MAX_REQUEST_WORK: each chain keyframe costs its step's work."""
    server = Server(chain_store, models="chainm")
    try:
        node = {"nodes": [{"id": 1, "label": "Hand"}]}
        instance = {"keyframes": [{} if k % 2 else node for k in range(256)]}
        response = httpx.post(
            f"{server.url}/v1/models/chainm/predict/batch",
            json={"instances": [instance] * 64},
            timeout=60,
        )
        assert response.status_code == 422, response.text[:300]
        detail = error_of(response)
        assert detail["code"] == "limit_exceeded" and detail["field"] == "instances", detail
        assert "GNET_MAX_REQUEST_WORK = 32768" in detail["message"]
        one = httpx.post(
            f"{server.url}/v1/models/chainm/predict", json={"keyframes": [node, {}]}, timeout=60
        )
        assert one.status_code == 200, one.text  # a small chain request is still served
    finally:
        server.stop()


# -- 4: nothing is loaded, or looked up, for a caller without a key -------------------------


def _more_versions(store: Path, name: str, count: int) -> None:
    """``count`` more versions of ``name``, copies of its production version's files."""
    models = ModelStore(store)
    manifest = models.load(name).manifest
    folder = store / name / "versions" / str(manifest.version)
    files = {rel: folder / rel for rel in manifest.files}
    for _ in range(count):
        models.publish(
            name,
            files,
            training=manifest.training,
            data_fingerprint=manifest.data_fingerprint,
            input_spec=manifest.input_spec,
            classes=manifest.classes,
            metrics=manifest.metrics,
            onnx=manifest.onnx,
            family=manifest.family,
        )


def test_4_unauthenticated_version_requests_load_nothing(
    trained_store: Path, keys: Path, tmp_path: Path, frames: list[dict[str, Any]]
) -> None:
    """Eight versions of maniac, production at 1; 22 requests without a key that name
    versions 2..8 (v2 REST ready and metadata, v1 predict, gRPC ModelReady): every one a
    401 naming X-Api-Key, and not one version loaded. With a key, version 2 loads."""
    import shutil

    store = tmp_path / "store"
    shutil.copytree(trained_store / "maniac", store / "maniac")
    _more_versions(store, "maniac", 7)
    server = Server(store, models="maniac", api_keys_file=str(keys))
    try:
        statuses = []
        with httpx.Client(base_url=server.url, timeout=30) as client:
            for round_ in range(3):
                for version in range(2, 9):
                    path = f"/v2/models/maniac/versions/{version}"
                    response = client.get(path + "/ready" if round_ < 2 else path)
                    statuses.append(response.status_code)
                    assert "X-Api-Key" in error_of(response)["message"], response.text
            body = {"keyframes": frames[:2]}
            response = client.post("/v1/models/maniac/predict?version=2", json=body)
            statuses.append(response.status_code)
        assert statuses == [401] * 22, statuses
        with grpc.insecure_channel(_grpc_address(server)) as channel:
            ready = channel.unary_unary("/inference.GRPCInferenceService/ModelReady")
            from service.grpc import grpc_predict_v2_pb2 as pb

            request = pb.ModelReadyRequest(name="maniac", version="3").SerializeToString()
            with pytest.raises(grpc.RpcError) as caught:
                ready(request, timeout=10)
            assert caught.value.code() == grpc.StatusCode.UNAUTHENTICATED
        metrics = httpx.get(f"{server.url}/metrics", headers={"X-API-Key": OTHER}, timeout=10).text
        loaded = [
            line
            for line in metrics.splitlines()
            if line.startswith("gnet_model_loads_total{") and not line.endswith(" 0.0")
        ]
        assert loaded and all('version="1"' in line for line in loaded), loaded
        keyed = httpx.get(
            f"{server.url}/v2/models/maniac/versions/2/ready",
            headers={"X-API-Key": NEIGHBOUR},
            timeout=60,
        )
        assert keyed.status_code == 200 and keyed.json()["ready"] is True, keyed.text
    finally:
        server.stop()


def _footprint_mb(server: Server, name: str, version: int) -> float:
    line = server.wait_for_log(
        lambda line: (
            line.get("model") == name
            and line.get("version") == str(version)
            and "footprint_mb" in line
        ),
        60,
    )
    return float(line["footprint_mb"])


def test_4_versions_pinned_by_live_sequences_stay_within_the_memory_budget(
    chain_store: Path, tmp_path: Path
) -> None:
    """Eight versions of a chain model; a sequence started on each in turn: the versions
    that fit GNET_MODEL_MEMORY_MB start (429 naming it past that, never an eviction of a
    live sequence's version: every started sequence steps on), RSS stays under the budget
    plus 200 MB, and once the sequences end a refused version starts."""
    import shutil

    store = tmp_path / "store"
    shutil.copytree(chain_store / "chainm", store / "chainm")
    _more_versions(store, "chainm", 7)
    probe = Server(store, models="chainm", model_memory_mb="100000")
    try:
        footprint = _footprint_mb(probe, "chainm", 1)
    finally:
        probe.stop()
    budget = 2.5 * footprint
    server = Server(store, models="chainm", model_memory_mb=f"{budget:.1f}")
    node = {"nodes": [{"id": 1, "label": "Hand"}]}
    try:
        base = f"{server.url}/v1/models/chainm/sequences"
        statuses = {}
        for version in range(1, 9):
            start = {"keyframes": [node], "start": True}
            response = httpx.post(f"{base}/s-{version}?version={version}", json=start, timeout=60)
            statuses[version] = response.status_code
            if response.status_code != 200:
                assert response.status_code == 429, response.text
                assert "GNET_MODEL_MEMORY_MB" in error_of(response)["message"]
                assert response.headers["retry-after"]
        started = [v for v, status in statuses.items() if status == 200]
        assert 2 <= len(started) < 8, (footprint, statuses)
        rss = rss_mb(server)
        print(
            f"\nchain version {footprint:.0f} MB, budget {budget:.0f} MB: {statuses}, RSS {rss:.0f}"
        )
        assert rss < budget + 200, f"RSS {rss:.0f} MB, budget {budget:.0f} MB"
        for version in started:  # no live sequence lost its version
            step = httpx.post(f"{base}/s-{version}", json={"keyframes": [{}]}, timeout=60)
            assert step.status_code == 200 and step.json()["version"] == version, step.text
            assert step.json()["step"] == 2
        for version in started:
            assert httpx.delete(f"{base}/s-{version}", timeout=60).status_code == 200
        refused = min(v for v, status in statuses.items() if status == 429)
        start = {"keyframes": [node], "start": True}
        again = httpx.post(f"{base}/s-{refused}?version={refused}", json=start, timeout=60)
        assert again.status_code == 200, again.text
    finally:
        server.stop()


# -- 9: readiness per model, the last good version, a broken aliases.json, /metrics -------


def _flip_last_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF
    path.write_bytes(bytes(data))


def test_9_readiness_is_per_model_and_a_corrupt_latest_falls_back(
    trained_store: Path, tmp_path: Path, frames: list[dict[str, Any]]
) -> None:
    """maniac without an alias, its latest version (2) corrupt: maniac:1 serves from the
    start. msrc9 with a garbage aliases.json (issue 30: before, 404 while /readyz stayed
    200) and a garbage history.jsonl (issue 35: else the aliases the history replays to
    answer, tests/test_alias_recovery.py): its latest verified version serves, and why is
    said in /v1/models, in /readyz's ``degraded`` and in the log; GNET_REQUIRED_MODELS
    naming it is met."""
    import shutil

    store = tmp_path / "store"
    for name in ("maniac", "msrc9"):
        shutil.copytree(trained_store / name, store / name)
    (store / "maniac" / "aliases.json").write_text("{}")
    _more_versions(store, "maniac", 1)
    _flip_last_byte(store / "maniac" / "versions" / "2" / "model.onnx")
    (store / "msrc9" / "aliases.json").write_text("garbage {")
    history = store / "msrc9" / "history.jsonl"
    history.write_text("garbage\n" + history.read_text())
    server = Server(store, wait=False)
    try:
        server.wait_for_log(lambda line: "serving maniac:1" in line.get("message", ""), 90)
        server.wait_for_log(lambda line: "serving msrc9:1" in line.get("message", ""), 90)
        ready = httpx.get(f"{server.url}/readyz", timeout=10)
        assert ready.status_code == 200, ready.text
        body = ready.json()
        assert body["models"] == {"maniac": 1, "msrc9": 1}, body
        assert body["unready"] == {}, body
        assert "aliases.json cannot be read" in body["degraded"]["msrc9"], body
        assert "nor its history" in body["degraded"]["msrc9"], body
        assert "latest verified" in body["degraded"]["msrc9"], body
        info = httpx.get(f"{server.url}/v1/models/msrc9", timeout=10).json()
        assert info["serving"] == 1 and "aliases.json" in info["problem"], info
        assert httpx.get(f"{server.url}/v1/models/maniac", timeout=10).json()["problem"] is None
        server.wait_for_log(
            lambda line: (
                line.get("level") == "warning"
                and "msrc9: aliases.json cannot be read" in line.get("message", "")
            ),
            10,
        )
        answer = httpx.post(
            f"{server.url}/v1/models/maniac/predict", json={"keyframes": frames[:3]}, timeout=30
        )
        assert answer.status_code == 200 and answer.json()["version"] == 1, answer.text
    finally:
        server.stop()
    strict = Server(store, wait=False, required_models="maniac,msrc9")
    try:
        strict.wait_for_log(lambda line: "serving msrc9:1" in line.get("message", ""), 90)
        strict.wait_for_log(lambda line: "serving maniac:1" in line.get("message", ""), 90)
        ready = httpx.get(f"{strict.url}/readyz", timeout=10)
        assert ready.status_code == 200, ready.text
        assert "msrc9" in ready.json()["degraded"], ready.text
    finally:
        strict.stop()


def test_9_metrics_need_a_key_and_refusals_state_the_callers_own_totals(
    trained_store: Path, keys: Path, frames: list[dict[str, Any]]
) -> None:
    server = Server(trained_store, models="maniac", api_keys_file=str(keys), max_sequences="1")
    try:
        bare = httpx.get(f"{server.url}/metrics", timeout=10)
        assert bare.status_code == 401, bare.text[:200]
        assert "gnet_sequences_live" not in bare.text
        keyed = httpx.get(f"{server.url}/metrics", headers={"X-API-Key": OTHER}, timeout=10)
        assert keyed.status_code == 200 and "gnet_sequences_live" in keyed.text
        base = f"{server.url}/v1/models/maniac/sequences"
        first = httpx.post(
            f"{base}/a", json={"keyframes": frames[:1], "start": True}, headers={"X-API-Key": OTHER}
        )
        assert first.status_code == 200, first.text
        second = httpx.post(
            f"{base}/b",
            json={"keyframes": frames[:1], "start": True},
            headers={"X-API-Key": ATTACKER},
        )
        assert second.status_code == 429, second.text
        message = error_of(second)["message"]
        assert "GNET_MAX_SEQUENCES = 1" in message
        assert "1 live sequences" not in message  # another caller's count is not told
    finally:
        server.stop()


# -- 8: gRPC streams per caller ----------------------------------------------------------------


def test_8_grpc_streams_are_capped_per_caller(trained_store: Path, keys: Path) -> None:
    """One caller opens 2,000 ModelStreamInfer streams and holds them: 16 are served (each
    answers a malformed message with its error and stays open), every other one ends
    RESOURCE_EXHAUSTED naming GNET_CALLER_MAX_GRPC_STREAMS; another caller still streams."""
    server = Server(trained_store, models="maniac", api_keys_file=str(keys))

    async def attack(address: str) -> tuple[list[str], list[str]]:
        async with grpc.aio.insecure_channel(address) as channel:
            open_ = channel.stream_stream(STREAM)
            held = []

            async def one(key: str, send: bool) -> str:
                call = open_(metadata=[("x-api-key", key)])
                held.append(call)
                try:
                    if send:
                        await call.write(b"\xff\xff")  # malformed: answered, stays open
                    reply = await asyncio.wait_for(call.read(), 30)
                except TimeoutError:
                    return "held open, unrefused"
                except (grpc.aio.AioRpcError, asyncio.InvalidStateError):
                    reply = grpc.aio.EOF
                if reply is not grpc.aio.EOF:
                    return "served"
                return f"{(await call.code()).name}: {await call.details()}"

            # 16 served and held open; then 1,984 more of the same caller, 124 at a time
            # (a refused stream ends at once, so at most 140 are ever open together)
            outcomes = list(await asyncio.gather(*(one(ATTACKER, True) for _ in range(16))))
            for _ in range(0, 1984, 124):
                batch = await asyncio.gather(*(one(ATTACKER, False) for _ in range(124)))
                outcomes += batch
                if any(not o.startswith("RESOURCE_EXHAUSTED") for o in batch):
                    break  # the cap did not hold: no need to open the rest
            other = await one(OTHER, True)
            for call in held:
                call.cancel()
            return outcomes, [other]

    try:
        outcomes, other = asyncio.run(attack(_grpc_address(server)))
        served = [o for o in outcomes if o == "served"]
        refused = [o for o in outcomes if o.startswith("RESOURCE_EXHAUSTED")]
        assert len(served) == 16, {o[:60] for o in outcomes}
        assert len(outcomes) == 2000, {o[:60] for o in outcomes}
        assert len(refused) == 2000 - 16, {o[:60] for o in outcomes}
        assert "GNET_CALLER_MAX_GRPC_STREAMS = 16" in refused[0]
        assert other == ["served"]
    finally:
        server.stop()


# -- 6, 7: start-up refusals ---------------------------------------------------------------------


def _serve_fails(tmp_path: Path, **settings: str) -> tuple[int, list[str]]:
    import os

    env = {k: v for k, v in os.environ.items() if not k.startswith("GNET_")}
    env.update(GNET_STORE=str(tmp_path / "store"), GNET_GRPC_PORT="0")
    env.update({f"GNET_{k.upper()}": v for k, v in settings.items()})
    done = subprocess.run(
        gnet("serve", "--port", "0"),
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    return done.returncode, done.stderr.splitlines()


def test_6_a_missing_keys_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    status, lines = _serve_fails(tmp_path, api_keys_file=str(tmp_path / "keys.json"))
    assert status == 2, lines
    assert len(lines) == 1, lines
    assert "cannot read API keys file" in lines[0] and "keys.json" in lines[0]


def test_7_the_documented_example_key_is_refused_at_start(tmp_path: Path) -> None:
    example = (REPO / "deploy" / "sequence.env.example").read_text()
    (line,) = [ln for ln in example.splitlines() if ln.startswith("GNET_SEQUENCE_KEY=")]
    status, lines = _serve_fails(tmp_path, sequence_key=line.split("=", 1)[1])
    assert status == 2, lines
    assert len(lines) == 1 and "example key" in lines[0], lines


# -- 9: a duplicated key, one rule on every transport ---------------------------------------------


def test_9_a_duplicated_api_key_is_refused_on_every_transport(
    trained_store: Path, keys: Path, frames: list[dict[str, Any]]
) -> None:
    """The same key, or two keys, sent twice: 401 on REST, UNAUTHENTICATED on gRPC, close
    1008 on the WebSocket, each saying it was sent twice (never read first or last)."""
    server = Server(trained_store, models="maniac", api_keys_file=str(keys))
    try:
        twice = [("x-api-key", NEIGHBOUR), ("x-api-key", ATTACKER)]
        body = json.dumps({"keyframes": frames[:2]}).encode()
        for path in ("/v1/models/maniac/predict", "/v1/models/maniac/sequences/s-1"):
            response = httpx.post(
                f"{server.url}{path}",
                content=body,
                headers=[*twice, ("content-type", "application/json")],
                timeout=30,
            )
            assert response.status_code == 401, response.text
            assert "sent 2 times" in error_of(response)["message"]
        ws_url = server.url.replace("http://", "ws://") + "/v1/models/maniac/stream"
        with connect(ws_url, additional_headers=twice) as ws:
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
            assert "sent 2 times" in closed.value.rcvd.reason
        with grpc.insecure_channel(_grpc_address(server)) as channel:
            infer = channel.unary_unary("/inference.GRPCInferenceService/ModelInfer")
            with pytest.raises(grpc.RpcError) as caught:
                infer(b"", metadata=twice, timeout=10)
            assert caught.value.code() == grpc.StatusCode.UNAUTHENTICATED
            assert "sent 2 times" in (caught.value.details() or "")
    finally:
        server.stop()
