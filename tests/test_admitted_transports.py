"""Issue 25's guard: no transport reaches a predictor around admission.

Every call into the predict path (``service/batching.py``) is counted in
``gnet_model_calls_total{admitted}`` by whether it runs inside an admitted request
(``service/dataplane/admission.py``). Through a real ``gnet serve``, each transport is
used once — v1 predict, batch and embed, a v1 REST sequence step, a WebSocket step, v2
REST infer and a v2 sequence step, gRPC ModelInfer and ModelStreamInfer — and not one
call ran unadmitted. That the count can fail is shown in process: a call made outside
any admitted request is counted ``admitted="false"``.
"""

from __future__ import annotations

import asyncio
import json
import queue
from pathlib import Path
from typing import Any

import httpx
import pytest
import tritonclient.grpc as triton_grpc
import tritonclient.http as triton_http
from websockets.sync.client import connect

from model_store import ModelStore
from scene_graph import InputSpec, Sequence
from service.batching import MicroBatcher
from service.dataplane.admission import Admission, admitted_caller
from service.metrics import Metrics
from tests.sequence_transports import _tensors, windows
from tests.service_fixtures import Server, trained_store

__all__ = ["trained_store"]

pytestmark = pytest.mark.slow


def _calls(server: Server) -> dict[str, float]:
    counts = {"true": 0.0, "false": 0.0}
    for line in httpx.get(f"{server.url}/metrics", timeout=10).text.splitlines():
        if line.startswith("gnet_model_calls_total{"):
            counts[line.split('admitted="')[1].split('"')[0]] = float(line.rsplit(" ", 1)[1])
    return counts


def test_every_transport_reaches_the_predictor_through_admission(
    trained_store: Path, data_root: Path
) -> None:
    from training.data.maniac import load_maniac

    frames: list[dict[str, Any]] = load_maniac(data_root)["test"][0].sequence.model_dump(
        mode="json"
    )["keyframes"]
    spec = InputSpec(**ModelStore(trained_store).load("maniac").manifest.input_spec)
    graphs = windows(Sequence.model_validate({"keyframes": frames[:3]}), spec)
    server = Server(trained_store, models="maniac")
    try:
        before = _calls(server)
        url = f"{server.url}/v1/models/maniac"
        body = {"keyframes": frames[:3]}
        for path, payload in (
            ("/predict", body),
            ("/predict/batch", {"instances": [body, body]}),
            ("/embed", body),
            ("/sequences/rest-1", {"keyframes": frames[:1], "start": True}),
        ):
            response = httpx.post(f"{url}{path}", json=payload, timeout=60)
            assert response.status_code == 200, (path, response.text)
        with connect(server.url.replace("http://", "ws://") + "/v1/models/maniac/stream") as ws:
            ws.send(json.dumps(frames[0]))
            assert json.loads(ws.recv(timeout=30))["step"] == 1
        http = triton_http.InferenceServerClient(server.url.removeprefix("http://"))
        try:
            http.infer("maniac", _tensors(graphs[0], triton_http))
            http.infer("maniac", _tensors(graphs[0], triton_http), sequence_id=9,
                       sequence_start=True)  # fmt: skip
        finally:
            http.close()
        line = server.wait_for_log(lambda line: line.get("event") == "listening", 5)
        rpc = triton_grpc.InferenceServerClient(f"127.0.0.1:{line['grpc_port']}")
        try:
            rpc.infer("maniac", _tensors(graphs[1], triton_grpc))
            answers: queue.Queue[Any] = queue.Queue()
            rpc.start_stream(callback=lambda result, error: answers.put((result, error)))
            rpc.async_stream_infer("maniac", _tensors(graphs[2], triton_grpc))
            _, error = answers.get(timeout=30)
            assert error is None, error
            rpc.stop_stream()
        finally:
            rpc.close()
        after = _calls(server)
        assert after["false"] == before["false"] == 0, after
        assert after["true"] - before["true"] >= 9, (before, after)  # nine calls, nine counts
    finally:
        server.stop()


def test_a_call_around_admission_is_counted_unadmitted() -> None:
    metrics = Metrics()
    batcher = MicroBatcher(4, 0.0, model_calls=metrics.model_calls, admitted=admitted_caller)
    admission = Admission(4, 4)

    async def calls() -> None:
        await batcher.call(lambda: 1)  # no admitted request: a bypass
        async with admission.admit("peer:test"):
            await batcher.call(lambda: 2)

    try:
        asyncio.run(calls())
    finally:
        batcher.close()
    text = metrics.exposition().decode()
    assert 'gnet_model_calls_total{admitted="false"} 1.0' in text
    assert 'gnet_model_calls_total{admitted="true"} 1.0' in text
