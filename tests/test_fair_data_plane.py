"""The data plane's one HTTP entry (issue 30): model work answered directly as FastAPI
answered it, a chain batch that can only be refused refused before it is parsed, a caller
over its byte rate waiting on itself, and a v2 sequence step decoded and run on the one
version its sequence is pinned to."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from benchmarks.noisy_neighbour import heaviest_body, served_node_cap
from model_store import ModelStore, copy_version
from scene_graph import InputSpec, Sequence, featurize_last_window
from service import v2
from service.http_direct import direct_route
from service.settings import Settings
from tests.service_fixtures import Server, copy_store, error_of, in_process_client, trained_store
from training.data.maniac import ACTIONS, load_maniac
from training.families.chain import CHAIN_DEFAULT, chain_spec, fit, publish_chain

__all__ = ["trained_store"]
KEY = "fair-data-plane-key-0123456789abcdef"


@pytest.fixture(scope="module")
def frames(data_root: Path) -> list[dict[str, Any]]:
    demo = load_maniac(data_root)["test"][0].sequence
    return list(demo.model_dump(mode="json")["keyframes"])


@pytest.fixture(scope="module")
def chain_store(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    sequences = load_maniac(data_root)
    recipe = CHAIN_DEFAULT.with_overrides(trees=5)
    trained = fit(recipe, chain_spec(recipe), list(ACTIONS), sequences["training"], seed=0)
    store = ModelStore(tmp_path_factory.mktemp("fair-chain-store"))
    report = tmp_path_factory.mktemp("fair-chain-report")
    publish_chain(
        store, "maniac", trained, sequences, {"splits": {}}, data_root, report, alias="production"
    )
    return store.root


@pytest.fixture(scope="module")
def gnet_server(trained_store: Path) -> Iterator[Server]:
    server = Server(trained_store, models="maniac")
    try:
        yield server
    finally:
        server.stop()


def _counted(server: Server, prefix: str) -> float:
    metrics = httpx.get(f"{server.url}/metrics", timeout=10).text
    return sum(
        float(line.rsplit(" ", 1)[1]) for line in metrics.splitlines() if line.startswith(prefix)
    )


def _route_count(server: Server, route: str) -> float:
    metrics = httpx.get(f"{server.url}/metrics", timeout=10).text
    return sum(
        float(line.rsplit(" ", 1)[1])
        for line in metrics.splitlines()
        if line.startswith("gnet_requests_total{") and f'route="{route}"' in line
    )


def _without_request_id(document: dict[str, Any]) -> dict[str, Any]:
    detail = dict(document.get("detail", {}))
    detail.pop("request_id", None)
    return {**document, "detail": detail} if "detail" in document else document


def test_model_work_answers_alike_directly_and_through_fastapi(
    gnet_server: Server, frames: list[dict[str, Any]], trained_store: Path
) -> None:
    """An unknown query parameter is not a direct route: FastAPI answers it. Both answer
    the same, right or wrong, and both are counted under the route's template. That the
    two really are two paths is asserted first, for v1 and v2 alike."""
    for path in ("/v1/models/maniac/predict", "/v2/models/maniac/infer"):
        assert direct_route({"path": path, "query_string": b""}, echo=False) is not None
        assert direct_route({"path": path, "query_string": b"unknown=1"}, echo=False) is None
    base = f"{gnet_server.url}/v1/models/maniac/predict"
    before = _route_count(gnet_server, "/v1/models/{name}/predict")
    bodies: list[Any] = [
        {"keyframes": frames[:4]},
        {"keyframes": frames[:1] * 300},  # over GNET_MAX_KEYFRAMES
        {"keyframes": [{"nodes": [{"id": 1, "label": "Nope"}]}]},  # not in the vocabulary
        {"keyframes": [{"nodes": [], "edges": [{"source": 1, "target": 2}]}]},  # bad schema
    ]
    for body in bodies:
        direct = httpx.post(base, json=body, timeout=30)
        routed = httpx.post(f"{base}?unknown=1", json=body, timeout=30)
        assert direct.status_code == routed.status_code, (direct.text, routed.text)
        assert _without_request_id(direct.json()) == _without_request_id(routed.json())
    assert httpx.post(f"{base}?version=1", json=bodies[0], timeout=30).json()["version"] == 1
    assert httpx.post(f"{base}?version=0", json=bodies[0], timeout=30).status_code == 422
    after = _route_count(gnet_server, "/v1/models/{name}/predict")
    assert after - before >= 2 * len(bodies), (before, after)

    spec = InputSpec(**ModelStore(trained_store).load("maniac").manifest.input_spec)
    feeds = featurize_last_window(Sequence.model_validate(bodies[0]), spec).feeds()
    types = {"x": "FP32", "edge_index": "INT64", "edge_type": "INT64", "graph_sizes": "INT64"}
    tensors = [
        {"name": n, "shape": list(a.shape), "datatype": types[n], "data": a.ravel().tolist()}
        for n, a in feeds.items()
    ]
    infer = f"{gnet_server.url}/v2/models/maniac/infer"
    for body in ({"inputs": tensors}, {"inputs": tensors[:2]}):
        direct = httpx.post(infer, json=body, timeout=30)
        routed = httpx.post(f"{infer}?unknown=1", json=body, timeout=30)
        versioned = httpx.post(f"{gnet_server.url}/v2/models/maniac/versions/1/infer", json=body)
        assert direct.status_code == routed.status_code == versioned.status_code
        assert _without_request_id(direct.json()) == _without_request_id(routed.json())


def test_a_rest_sequence_step_answers_alike_directly_and_through_fastapi(
    gnet_server: Server, frames: list[dict[str, Any]]
) -> None:
    """A REST sequence step takes the direct path too (before: FastAPI's routing), and
    answers every step of a sequence, a bad keyframe, an unknown sequence and an unknown
    model as the FastAPI route does (``?unknown=1`` sends it there), counted under the
    route's template."""
    step = {"path": "/v1/models/maniac/sequences/s-1", "query_string": b"", "method": "POST"}
    assert direct_route(step, echo=False) is not None
    assert direct_route({**step, "method": "DELETE"}, echo=False) is None
    assert direct_route({**step, "path": "/v1/models/maniac/sequences/a%20b"}, echo=False) is None
    template = "/v1/models/{name}/sequences/{sequence_id}"
    before = _route_count(gnet_server, template)
    bodies: list[tuple[str, dict[str, Any]]] = [
        ("maniac", {"keyframes": frames[:2], "start": True}),
        ("maniac", {"keyframes": frames[2:3]}),
        ("maniac", {"keyframes": [{"nodes": [{"id": 1, "label": "Nope"}]}]}),
        ("maniac", {"keyframes": frames[3:4], "end": True}),
        ("maniac", {"keyframes": frames[4:5]}),  # ended: unknown now
        ("nope", {"keyframes": frames[:1], "start": True}),
    ]
    for model, body in bodies:
        base = f"{gnet_server.url}/v1/models/{model}/sequences"
        direct = httpx.post(f"{base}/direct", json=body, timeout=30)
        routed = httpx.post(f"{base}/routed?unknown=1", json=body, timeout=30)
        assert direct.status_code == routed.status_code, (direct.text, routed.text)
        mine, theirs = _without_request_id(direct.json()), _without_request_id(routed.json())
        if direct.status_code == 200:
            assert mine.pop("sequence_id") == "direct" and theirs.pop("sequence_id") == "routed"
            assert mine.pop("state") and theirs.pop("state")  # tokens name their sequence
        named = json.dumps(mine).replace("'direct'", "'?'")
        assert named == json.dumps(theirs).replace("'routed'", "'?'")
    assert _route_count(gnet_server, template) - before >= 2 * len(bodies)


def test_a_chain_batch_over_its_work_is_refused_before_it_is_parsed(chain_store: Path) -> None:
    """64 instances × 256 one-node keyframes (740 KB): under the object bound of any model,
    over a chain model's work budget (8 units a keyframe). Refused with the message the
    parsed body would get, the full parse never run, /healthz answering meanwhile."""
    server = Server(chain_store, models="maniac")
    try:
        keyframe = {"nodes": [{"id": 1, "label": "Hand"}], "edges": []}
        body = json.dumps({"instances": [{"keyframes": [keyframe] * 256}] * 64}).encode()
        parsed = _counted(server, "gnet_bodies_parsed_total{")
        for _ in range(4):
            refused = httpx.post(
                f"{server.url}/v1/models/maniac/predict/batch",
                content=body,
                headers={"content-type": "application/json"},
                timeout=30,
            )
            assert refused.status_code == 422, refused.text[:300]
            detail = error_of(refused)
            assert detail["code"] == "limit_exceeded" and detail["field"] == "instances"
            assert "GNET_MAX_REQUEST_WORK = 32768" in detail["message"], detail
            assert detail["message"].startswith("147456 work units"), detail
            assert httpx.get(f"{server.url}/healthz", timeout=5).status_code == 200
        assert _counted(server, "gnet_bodies_parsed_total{") == parsed
        small = {"instances": [{"keyframes": [keyframe] * 4}] * 2}
        answer = httpx.post(f"{server.url}/v1/models/maniac/predict/batch", json=small)
        assert answer.status_code == 200 and len(answer.json()["results"]) == 2, answer.text
    finally:
        server.stop()


def test_keyframes_wider_than_a_chain_models_tracks_are_refused_before_the_parse(
    chain_store: Path, frames: list[dict[str, Any]]
) -> None:
    """The noisy neighbour's heaviest body against a chain model: 16 keyframes of 33 nodes
    and 1,024 edges (~1 MB), within the work budget, but no keyframe of it can be served
    (32 slots). Refused naming the first such keyframe's nodes and max_tracks, the full
    parse never run (before: an 85 ms parse, then the featurization's refusal); in a
    batch, naming its instance; a small body of it still gets the featurization's words."""
    nodes = [{**frames[0]["nodes"][i % len(frames[0]["nodes"])], "id": 1000 + i} for i in range(33)]
    pairs = [(a, b) for a in range(33) for b in range(33) if a != b][:1024]
    edges = [{"source": 1000 + a, "target": 1000 + b, "relation": "touching"} for a, b in pairs]
    wide = {"nodes": nodes, "edges": edges}
    server = Server(chain_store, models="maniac")
    try:
        base = f"{server.url}/v1/models/maniac"
        parsed = _counted(server, "gnet_bodies_parsed_total{")
        cases = (
            ("predict", {"keyframes": [frames[0], *[wide] * 15]}, "keyframes[1].nodes"),
            ("predict/batch", {"instances": [{"keyframes": [wide] * 8}] * 2}, "instances[0]."),
        )
        for route, body, field in cases:
            refused = httpx.post(f"{base}/{route}", json=body, timeout=30)
            assert refused.status_code == 422, refused.text[:300]
            detail = error_of(refused)
            assert detail["field"].startswith(field), detail
            assert "33 nodes in one keyframe" in detail["message"], detail
            assert "max_tracks" in detail["message"], detail
        assert _counted(server, "gnet_bodies_parsed_total{") == parsed
        small = httpx.post(f"{base}/predict", json={"keyframes": [wide]}, timeout=30)
        assert small.status_code == 422 and "max_tracks" in error_of(small)["message"]
        assert _counted(server, "gnet_bodies_parsed_total{") == parsed + 1
    finally:
        server.stop()


@pytest.mark.parametrize("framing", ["declared", "chunked"])
def test_a_caller_over_its_byte_rate_waits_on_itself(
    trained_store: Path, tmp_path: Path, frames: list[dict[str, Any]], framing: str
) -> None:
    """200 kB/s, a burst of one largest body (1 MiB): three 300 kB bodies go at once, the
    fourth waits for its bytes (about 0.8 s) and is answered, not refused; with a wait
    bound below that it is a 429 naming GNET_CALLER_MAX_WAIT_S. One policy whether the
    body declares its length or comes chunked (read at the caller's rate; before: a
    chunked body over the rate was refused at once, whatever the wait bound)."""
    text = json.dumps({"keyframes": frames[:6]})
    padded = (text[:-1] + " " * (300_000 - len(text)) + "}").encode()

    def body() -> bytes | Iterator[bytes]:
        if framing == "declared":
            return padded
        return (padded[i : i + 30_000] for i in range(0, len(padded), 30_000))

    keys = tmp_path / "keys.json"
    keys.write_text(json.dumps({"clients": [{"client": "rated", "key": KEY}]}))
    headers = {"X-API-Key": KEY, "content-type": "application/json"}
    for max_wait, expected in (("10", [200] * 4), ("0.2", [200, 200, 200, 429])):
        server = Server(
            trained_store,
            models="maniac",
            api_keys_file=str(keys),
            caller_bytes_per_s="200000",
            caller_max_wait_s=max_wait,
        )
        try:
            statuses, took = [], []
            with httpx.Client(base_url=server.url, timeout=30, headers=headers) as client:
                for _ in range(4):
                    started = time.perf_counter()
                    response = client.post("/v1/models/maniac/predict", content=body())
                    statuses.append(response.status_code)
                    took.append(time.perf_counter() - started)
            assert statuses == expected, (statuses, response.text)
            if expected[-1] == 200:
                assert took[-1] > 0.4 > max(took[:3]) - 0.2, took  # it waited, the rest did not
            else:
                assert "GNET_CALLER_MAX_WAIT_S = 0.2" in error_of(response)["message"]
                assert response.headers["retry-after"] == "1"
        finally:
            server.stop()


def test_a_v2_sequence_step_is_decoded_and_run_on_its_pinned_version(
    trained_store: Path, tmp_path: Path, frames: list[dict[str, Any]], monkeypatch: Any
) -> None:
    """A v2 sequence started on version 1 keeps stepping on version 1 once production moves
    to 2: its tensors are decoded against version 1's contract (before: the default's) and
    it answers as version 1; a sequence started afterwards runs on version 2."""
    store = ModelStore(copy_store(trained_store, tmp_path / "store"))
    spec = InputSpec(**store.load("maniac").manifest.input_spec)
    decoded: list[int] = []
    real = v2._decoded

    def spy(service: Any, parsed: Any, tail: bytes, model: Any, state: bool) -> Any:
        decoded.append(model.version)
        return real(service, parsed, tail, model, state)

    monkeypatch.setattr(v2, "_decoded", spy)
    types = {"x": "FP32", "edge_index": "INT64", "edge_type": "INT64", "graph_sizes": "INT64"}

    def body(t: int, sequence_id: str, start: bool) -> dict[str, Any]:
        window = Sequence.model_validate({"keyframes": frames[: t + 1]})
        feeds = featurize_last_window(window, spec).feeds()
        inputs = [
            {"name": n, "shape": list(a.shape), "datatype": types[n], "data": a.ravel().tolist()}
            for n, a in feeds.items()
        ]
        parameters = {"sequence_id": sequence_id, "sequence_start": start}
        return {"inputs": inputs, "parameters": parameters}

    async def scenario(client: httpx.AsyncClient) -> None:
        first = await client.post("/v2/models/maniac/infer", json=body(0, "pinned", True))
        assert first.status_code == 200 and first.json()["model_version"] == "1", first.text
        moved = copy_version(store, store, "maniac", 1).version
        store.promote("maniac", moved)
        for _ in range(200):
            if (await client.get("/v1/models/maniac")).json()["serving"] == moved:
                break
            await asyncio.sleep(0.05)
        else:
            raise AssertionError("production never moved")
        step = await client.post("/v2/models/maniac/infer", json=body(1, "pinned", False))
        assert step.status_code == 200 and step.json()["model_version"] == "1", step.text
        assert decoded == [1, 1], decoded
        fresh = await client.post("/v2/models/maniac/infer", json=body(0, "fresh", True))
        assert fresh.json()["model_version"] == str(moved) and decoded[-1] == moved

    async def run() -> None:
        settings = Settings(store=store.root, models=["maniac"], reload_interval_s=0.05)
        async with in_process_client(settings) as client:
            await scenario(client)

    asyncio.run(run())


def test_the_noisy_neighbours_heaviest_body_is_one_a_chain_model_runs(
    chain_store: Path, frames: list[dict[str, Any]]
) -> None:
    """The benchmark's abuser must send the heaviest body the served model admits: against
    a chain model, keyframes of its ``max_tracks`` nodes, not 33 (refused before the parse,
    which measured a refusal instead of a heavy request)."""
    shipped = Settings(store=str(chain_store))
    cap = served_node_cap(chain_store)
    assert cap == 32
    heavy = heaviest_body({"keyframes": frames}, shipped.max_edges, shipped.max_body_bytes, cap)
    assert all(len(k["nodes"]) == cap for k in heavy["keyframes"])
    assert all(len(k["edges"]) == cap * (cap - 1) for k in heavy["keyframes"])
    assert len(json.dumps(heavy)) > shipped.max_body_bytes // 2
    assert len(heaviest_body({"keyframes": frames}, 1024, 2**20)["keyframes"][0]["nodes"]) == 33

    async def run() -> int:
        settings = Settings(store=chain_store, models=["maniac"])
        async with in_process_client(settings) as client:
            answer = await client.post("/v1/models/maniac/predict", json=heavy, timeout=60)
            assert answer.status_code == 200, answer.text[:300]
            return int(answer.json()["keyframes"])

    assert asyncio.run(run()) == len(heavy["keyframes"])
