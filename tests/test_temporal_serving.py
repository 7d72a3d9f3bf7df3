"""A temporal model from export to answer: the step's contract, its parity gate over every
step of every test demo, and a real ``gnet serve`` answering whole sequences with it.

The network is freshly initialised (seeded), not trained: what is tested is that the
exported step, the service's fold of it and torch's fold agree, which needs no accuracy.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import torch

from model_store import ModelStore
from scene_graph import Sequence
from scene_graph.contract import STATE_INPUT
from tests.service_fixtures import Server, error_of
from tests.temporal_fixtures import CLASSES, publish_temporal, small_temporal
from training.data.maniac import load_split, maniac_spec
from training.data.step_windows import step_windows
from training.export import StepGraph, export_onnx
from training.model.temporal import TemporalGNet
from training.parity import ParityError, check_steps
from training.publish import temporal_exports

pytestmark = pytest.mark.slow


def _fold(model: TemporalGNet, sequence: Sequence, spec: Any) -> list[dict[str, np.ndarray]]:
    """Torch's answer after every keyframe: the step folded over the sequence."""
    state = model.initial_state(1)
    answers = []
    for graph in step_windows(sequence.keyframes, spec):
        x, edge_index, edge_type, sizes = (torch.from_numpy(a) for a in graph.feeds().values())
        with torch.inference_mode():
            recognition, prediction, state = model.step(x, edge_index, edge_type, sizes, state)
        answers.append(
            {"recognition": recognition.exp()[0].numpy(), "prediction": prediction.exp()[0].numpy()}
        )
    return answers


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> dict[str, Any]:
    spec = maniac_spec(position_features=True, relation_changes=True)
    demos = [d.sequence for d in load_split(data_root / "maniac", "test")]
    model = small_temporal(spec, seed=0)
    store = ModelStore(tmp_path_factory.mktemp("temporal-store"))
    manifest, parity = publish_temporal(store, model, spec, demos, data_root)
    return {
        "spec": spec,
        "demos": demos,
        "model": model,
        "store": store,
        "manifest": manifest,
        "parity": parity,
    }


def test_the_manifest_names_the_family_and_the_state(setup: dict[str, Any]) -> None:
    manifest, model = setup["manifest"], setup["model"]
    size = model.config.state_size
    assert manifest.family == "temporal"
    step = manifest.onnx["model"]
    assert [t["name"] for t in step["inputs"]][-1] == STATE_INPUT
    assert step["inputs"][-1]["shape"] == ["num_graphs", size]
    assert [t["name"] for t in step["outputs"]] == [
        "recognition_probs",
        "prediction_probs",
        "state_out",
    ]
    assert step["state"] == [
        {
            "input": "state",
            "output": "state_out",
            "dtype": "float32",
            "shape": [size],
            "initial": "zeros",
        }
    ]
    assert manifest.onnx["encoder"]["outputs"][0]["shape"] == ["num_graphs", 16]


def test_the_gate_covers_every_step_of_every_test_demo(setup: dict[str, Any]) -> None:
    steps = sum(len(d.keyframes) for d in setup["demos"])
    for key in ("model", "encoder"):
        report = setup["parity"][key]
        assert report.passed and report.windows == steps and report.max_abs_diff <= 1e-4
    gate = setup["manifest"].metrics["onnx_parity"]
    assert gate["passed"] and gate["graphs"]["model"]["windows"] == steps


def test_the_gate_refuses_another_models_step(setup: dict[str, Any], tmp_path: Path) -> None:
    spec, demos = setup["spec"], setup["demos"]
    (step,) = [
        e for e in temporal_exports(setup["model"], spec, CLASSES, demos[:2]) if e.key == "model"
    ]
    path = tmp_path / "other.onnx"
    export_onnx(StepGraph(small_temporal(spec, seed=1)), step.example, path, step.contract)
    report = check_steps(setup["model"], path, step.contract, demos[:2], spec)
    assert not report.passed and report.max_abs_diff > 1e-4

    def wrong(module: Any, example: Any, target: Path, contract: Any) -> dict[str, Any]:
        if isinstance(module, StepGraph):
            module = StepGraph(small_temporal(spec, seed=1))
        return export_onnx(module, example, target, contract)

    store = ModelStore(tmp_path / "store")
    with pytest.raises(ParityError, match=r"^model\.onnx disagrees.*not published"):
        publish_temporal(store, setup["model"], spec, demos[:2], Path(), exporter=wrong)
    assert store.models() == [] or store.versions("temporal") == []


@pytest.fixture(scope="module")
def client(setup: dict[str, Any]) -> Iterator[httpx.Client]:
    server = Server(setup["store"].root, max_keyframes="80")
    try:
        with httpx.Client(base_url=server.url, timeout=60) as http:
            yield http
    finally:
        server.stop()


def _probabilities(result: dict[str, Any], head: str) -> np.ndarray:
    return np.array([result[head]["probabilities"][c] for c in CLASSES])


def test_predict_runs_the_step_over_every_keyframe(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    """Every prefix of two test demos, and every whole test demo, equals torch's fold."""
    model, spec, demos = setup["model"], setup["spec"], setup["demos"]
    cases = [(d, t) for d in demos[:2] for t in range(len(d.keyframes))]
    cases += [(d, len(d.keyframes) - 1) for d in demos[2:]]
    folds = {id(d): _fold(model, d, spec) for d in demos}
    moved = 0.0
    for demo, t in cases:
        body = {"keyframes": demo.model_dump(mode="json")["keyframes"][: t + 1]}
        response = client.post("/v1/models/temporal/predict", json=body)
        assert response.status_code == 200, response.text
        answer = response.json()
        assert answer["keyframes"] == t + 1 and answer["version"] == 1
        for head in ("recognition", "prediction"):
            want = folds[id(demo)][t][head]
            np.testing.assert_allclose(_probabilities(answer, head), want, atol=1e-5, rtol=0)
        # The state matters: the last window alone, from the zero state, answers otherwise.
        alone = _fold(model, Sequence(keyframes=demo.keyframes[max(0, t - 3) : t + 1]), spec)
        moved = max(moved, float(np.abs(alone[-1]["recognition"] - want).max()))
    assert moved > 1e-3


def test_batch_answers_each_sequence_as_predict_does(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    model, spec, demos = setup["model"], setup["spec"], setup["demos"]
    instances = [d.model_dump(mode="json") for d in demos]
    response = client.post("/v1/models/temporal/predict/batch", json={"instances": instances})
    assert response.status_code == 200, response.text
    results = response.json()["results"]
    for demo, result in zip(demos, results, strict=True):
        assert result["keyframes"] == len(demo.keyframes)
        want = _fold(model, demo, spec)[-1]
        for head in ("recognition", "prediction"):
            np.testing.assert_allclose(_probabilities(result, head), want[head], atol=1e-5)
    bad = [instances[0], {"keyframes": [{"nodes": [{"id": 1, "label": "Dog"}], "edges": []}]}]
    refused = client.post("/v1/models/temporal/predict/batch", json={"instances": bad})
    assert refused.status_code == 422
    assert error_of(refused)["field"] == "instances[1].keyframes[0].nodes[0].label"


def test_v2_lists_the_state_and_runs_one_step(setup: dict[str, Any], client: httpx.Client) -> None:
    model, spec, demo = setup["model"], setup["spec"], setup["demos"][0]
    size = model.config.state_size
    metadata = client.get("/v2/models/temporal").json()
    assert {"name": "state", "datatype": "FP32", "shape": [-1, size]} in metadata["inputs"]
    assert metadata["outputs"][-1] == {"name": "state_out", "datatype": "FP32", "shape": [-1, size]}
    assert metadata["parameters"]["family"] == "temporal"
    graph = step_windows(demo.keyframes, spec)[5]
    state = np.random.default_rng(0).random((1, size), dtype=np.float32)
    feeds = {**graph.feeds(), STATE_INPUT: state}
    inputs = [
        {
            "name": n,
            "shape": list(a.shape),
            "datatype": "FP32" if a.dtype == np.float32 else "INT64",
            "data": a.ravel().tolist(),
        }
        for n, a in feeds.items()
    ]
    response = client.post("/v2/models/temporal/infer", json={"inputs": inputs})
    assert response.status_code == 200, response.text
    outputs = {o["name"]: np.array(o["data"]) for o in response.json()["outputs"]}
    with torch.inference_mode():
        recognition, _, new_state = model.step(*(torch.from_numpy(a) for a in feeds.values()))
    np.testing.assert_allclose(outputs["recognition_probs"], recognition.exp()[0], atol=1e-5)
    np.testing.assert_allclose(outputs["state_out"], new_state[0], atol=1e-5)
    without = client.post("/v2/models/temporal/infer", json={"inputs": inputs[:-1]})
    assert without.status_code == 422 and "state" in error_of(without)["message"]
    inputs[-1]["shape"], inputs[-1]["data"] = [1, size - 1], inputs[-1]["data"][:-1]
    wrong = client.post("/v2/models/temporal/infer", json={"inputs": inputs})
    assert wrong.status_code == 422 and error_of(wrong)["field"] == "inputs[4].shape"
