"""A chain model from fit to answer: its ONNX export and parity gate over every prefix of every
test demo, and a real ``gnet serve`` answering it over v1 REST, the WebSocket, v2 REST and
gRPC, the streams equal to ``/predict`` on each prefix and to the forests themselves.

The forests are small (20 trees): what is tested is that the export, the service's fold of
the featurization and the streams agree with sklearn, which needs no accuracy.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from model_store import ModelStore
from scene_graph import FeaturizationError, Sequence
from scene_graph.chain import ChainFeaturizer
from scene_graph.contract import chain_contract
from service.batching import MicroBatcher
from service.runtime import load_model
from tests.sequence_transports import (
    keyframes_of,
    max_difference,
    predict_prefixes,
    stream_grpc,
    stream_rest,
    stream_v2_http,
    stream_websocket,
)
from tests.service_fixtures import Server, error_of
from training.data.maniac import ACTIONS, load_maniac
from training.families.chain import (
    CHAIN_DEFAULT,
    chain_spec,
    fit,
    publish_chain,
)
from training.families.chain_export import check_prefixes, export_forests
from training.parity import ParityError
from training.perturb import rescaled, without_positions

pytestmark = pytest.mark.slow
CLASSES = list(ACTIONS)
HEADS = {"recognition": CLASSES, "prediction": CLASSES}


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> dict[str, Any]:
    sequences = load_maniac(data_root)
    recipe = CHAIN_DEFAULT.with_overrides(trees=20)
    trained = fit(recipe, chain_spec(recipe), CLASSES, sequences["training"], seed=0)
    store = ModelStore(tmp_path_factory.mktemp("chain-store"))
    report = tmp_path_factory.mktemp("chain-report")
    manifest, parity = publish_chain(
        store, "chain", trained, sequences, {"splits": {}}, data_root, report, alias="production"
    )
    return {
        "trained": trained,
        "test": sequences["test"],
        "store": store,
        "manifest": manifest,
        "parity": parity,
    }


def test_the_manifest_names_the_family_its_features_and_what_it_reads(
    setup: dict[str, Any],
) -> None:
    manifest, trained = setup["manifest"], setup["trained"]
    featurizer = ChainFeaturizer(trained.spec)
    assert manifest.family == "chain" and manifest.input_spec["positions"] is True
    model = manifest.onnx["model"]
    assert model["inputs"] == [
        {"name": "features", "dtype": "float32", "shape": ["num_graphs", featurizer.num_features]}
    ]
    assert [t["name"] for t in model["outputs"]] == ["recognition_probs", "prediction_probs"]
    assert model["state"] == [] and "encoder" not in manifest.onnx
    stored = {f for f in manifest.files if not f.startswith("report/")}
    assert stored == {"model.onnx", "model.json"}  # no pickle: the service reads ONNX and JSON


def test_the_gate_covers_every_prefix_of_every_test_demo(setup: dict[str, Any]) -> None:
    prefixes = sum(len(d.sequence.keyframes) for d in setup["test"])
    report = setup["parity"]["model"]
    assert report.passed and report.windows == prefixes and report.max_abs_diff <= 1e-5
    assert setup["manifest"].metrics["onnx_parity"]["passed"]


def test_the_gate_refuses_another_models_forests(
    setup: dict[str, Any], data_root: Path, tmp_path: Path
) -> None:
    trained = setup["trained"]
    other = fit(trained.recipe, trained.spec, CLASSES, setup["test"] * 6, seed=1)
    featurizer = ChainFeaturizer(trained.spec)
    contract = chain_contract(featurizer.num_features, HEADS)
    path = tmp_path / "other.onnx"
    export_forests(other.forests, path, contract)
    rows = [featurizer.sequence_features(d.sequence.keyframes) for d in setup["test"][:4]]
    report = check_prefixes(trained.forests, path, contract, rows)
    assert not report.passed and report.max_abs_diff > 1e-5
    store = ModelStore(tmp_path / "store")
    sequences = {"test": setup["test"][:4]}
    wrong = trained.__class__(**{**trained.__dict__, "forests": other.forests})
    with pytest.raises(ParityError, match=r"^model\.onnx disagrees.*not published"):
        publish_chain_with(store, trained, wrong, sequences, data_root, tmp_path)
    assert store.models() == []


def publish_chain_with(
    store: ModelStore, trained: Any, exported: Any, sequences: Any, root: Path, out: Path
) -> None:
    """Publish ``trained`` while the export writes ``exported``'s forests."""
    import training.families.chain_export as chain_export

    real = chain_export.export_forests

    def export_other(forests: Any, path: Path, contract: Any) -> dict[str, Any]:
        return real(exported.forests, path, contract)

    chain_export.export_forests = export_other
    try:
        publish_chain(store, "chain", trained, sequences, {"splits": {}}, root, out)
    finally:
        chain_export.export_forests = real


@pytest.fixture(scope="module")
def server(setup: dict[str, Any]) -> Iterator[Server]:
    server = Server(setup["store"].root, max_keyframes="150")
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def client(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=60) as http:
        yield http


def _forest_answers(setup: dict[str, Any], demo: Sequence) -> list[dict[str, np.ndarray]]:
    trained = setup["trained"]
    rows = ChainFeaturizer(trained.spec).sequence_features(demo.keyframes)
    proba = trained.forests.predict_proba(rows)
    return [{h: proba[h][t] for h in HEADS} for t in range(len(rows))]


def test_predict_equals_the_forests_on_every_prefix(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    for demo in [d.sequence for d in setup["test"][:3]]:
        got = predict_prefixes(client, "chain", demo, HEADS)
        assert max_difference(got, _forest_answers(setup, demo)) <= 1e-5
    instances = [d.sequence.model_dump(mode="json") for d in setup["test"]]
    response = client.post("/v1/models/chain/predict/batch", json={"instances": instances})
    assert response.status_code == 200, response.text
    for demo, result in zip(setup["test"], response.json()["results"], strict=True):
        assert result["keyframes"] == len(demo.sequence.keyframes)
        want = _forest_answers(setup, demo.sequence)[-1]
        for head in HEADS:
            answered = np.array([result[head]["probabilities"][c] for c in CLASSES])
            np.testing.assert_allclose(answered, want[head], atol=1e-5)


def test_the_streams_equal_predict_on_every_transport(
    setup: dict[str, Any], server: Server, client: httpx.Client
) -> None:
    grpc = server.wait_for_log(lambda line: line.get("event") == "listening", 5)["grpc_port"]
    for i, demo in enumerate(d.sequence for d in setup["test"][:2]):
        want = predict_prefixes(client, "chain", demo, HEADS)
        streams = {
            "rest": stream_rest(client, "chain", demo, HEADS, f"chain-rest-{i}"),
            "websocket": stream_websocket(server.url, "chain", demo, HEADS),
            "v2": stream_v2_http(server.url, "chain", demo, None, HEADS, f"chain-v2-{i}"),
            "grpc": stream_grpc(f"127.0.0.1:{grpc}", "chain", demo, None, HEADS, 7000 + i),
        }
        for transport, got in streams.items():
            assert max_difference(got, want) <= 1e-5, transport


def test_a_sequence_resumes_from_its_token(setup: dict[str, Any], client: httpx.Client) -> None:
    demo = setup["test"][5].sequence
    frames = keyframes_of(demo)
    half = len(frames) // 2
    token = None
    for t, frame in enumerate(frames[:half]):
        reply = client.post(
            "/v1/models/chain/sequences/first", json={"keyframes": [frame], "start": t == 0}
        ).json()
        token = reply["state"]
    assert token is not None
    # A token resumes its own sequence id only (issue 18): under another id it is refused.
    body = {"keyframes": [frames[half]], "start": True, "state": token}
    elsewhere = client.post("/v1/models/chain/sequences/second", json=body)
    assert elsewhere.status_code == 422 and "belongs to sequence" in elsewhere.text
    resumed = client.post("/v1/models/chain/sequences/first", json=body)
    assert resumed.status_code == 200, resumed.text
    want = _forest_answers(setup, demo)[half]
    got = resumed.json()["recognition"]["probabilities"]
    np.testing.assert_allclose([got[c] for c in CLASSES], want["recognition"], atol=1e-5)
    assert resumed.json()["step"] == half + 1


def test_rescaled_and_positionless_demos_are_answered(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    for labelled in setup["test"][::3]:
        base = client.post(
            "/v1/models/chain/predict", json=labelled.sequence.model_dump(mode="json")
        ).json()
        for variant in (rescaled(labelled, 1000.0), without_positions(labelled)):
            response = client.post(
                "/v1/models/chain/predict", json=variant.sequence.model_dump(mode="json")
            )
            assert response.status_code == 200, response.text
            if variant.sequence.keyframes[0].nodes[0].position is not None:  # ×1000
                got = response.json()["recognition"]
                assert got["label"] == base["recognition"]["label"]
                assert got["probabilities"] == pytest.approx(base["recognition"]["probabilities"])


def test_the_api_describes_a_chain_model(setup: dict[str, Any], client: httpx.Client) -> None:
    info = client.get("/v1/models/chain").json()
    spec = info["input_spec"]
    assert spec["reads"] == ["id", "label", "relation", "position"] and spec["window"] is None
    assert spec["num_features"] == ChainFeaturizer(setup["trained"].spec).num_features
    assert info["versions"][0]["family"] == "chain"
    metadata = client.get("/v2/models/chain").json()
    assert metadata["inputs"][0]["name"] == "features"


def test_v2_infers_on_features_and_refuses_bad_ones(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    demo = setup["test"][0].sequence
    rows = ChainFeaturizer(setup["trained"].spec).sequence_features(demo.keyframes)
    body: dict[str, Any] = {
        "inputs": [
            {
                "name": "features",
                "shape": list(rows.shape),
                "datatype": "FP32",
                "data": rows.ravel().tolist(),
            }
        ]
    }
    response = client.post("/v2/models/chain/infer", json=body)
    assert response.status_code == 200, response.text
    outputs = {
        o["name"]: np.array(o["data"]).reshape(o["shape"]) for o in response.json()["outputs"]
    }
    want = setup["trained"].forests.predict_proba(rows)["recognition"]
    np.testing.assert_allclose(outputs["recognition_probs"], want, atol=1e-5)
    body["inputs"][0]["data"][3] = "x"
    assert client.post("/v2/models/chain/infer", json=body).status_code == 422
    step = {
        "parameters": {"sequence_id": "bad", "sequence_start": True},
        "inputs": [{"name": "keyframe", "shape": [1], "datatype": "BYTES", "data": ["{}x"]}],
    }
    refused = client.post("/v2/models/chain/infer", json=step)
    assert refused.status_code == 422 and error_of(refused)["field"].startswith("inputs[0].data")


def test_concurrent_whole_sequences_run_as_one_call_and_fail_alone(
    setup: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Five concurrent ``/predict`` sequences of a chain model meet in one predictor call
    (before: one call each, on as many batch threads, fighting over the GIL), and each
    answer is its sequence's alone; a sixth with a keyframe the model refuses fails alone,
    naming its own field, and the others are answered from the call rerun one by one."""
    store = setup["store"]
    model = load_model(store, "chain", store.load("chain").version, threads=1)
    demos = [d.sequence for d in setup["test"][:5]]
    bad = Sequence.model_validate({"keyframes": [{"nodes": [{"id": 1, "label": "Dog"}]}]})
    calls: list[int] = []
    original = model.predictor.predict_sequences

    def counted(sequences: Any, batch: bool = False) -> Any:
        calls.append(len(sequences))
        return original(sequences, batch)

    monkeypatch.setattr(model.predictor, "predict_sequences", counted)

    async def run(chosen: list[Sequence]) -> list[Any]:
        batcher = MicroBatcher(max_batch=8, wait_s=0.05)
        try:
            asks = (batcher.predict_sequences(model, [s], batch=False) for s in chosen)
            return list(await asyncio.gather(*asks, return_exceptions=True))
        finally:
            batcher.close()

    together = asyncio.run(run(demos))
    assert calls == [5]
    for demo, answer in zip(demos, together, strict=True):
        alone = original([demo])
        assert all(np.array_equal(answer[head], alone[head]) for head in alone)
    del calls[:]
    mixed = asyncio.run(run([*demos[:2], bad, *demos[2:]]))
    assert calls == [6, 1, 1, 1, 1, 1, 1]  # the failed call, then each alone
    assert isinstance(mixed[2], FeaturizationError) and "Dog" in str(mixed[2])
    assert mixed[2].field == "keyframes[0].nodes[0].label"
    for answer, right in zip([*mixed[:2], *mixed[3:]], together, strict=True):
        assert all(np.array_equal(answer[head], right[head]) for head in right)
