"""ONNX export, the parity gate, and publishing a trained model to the store."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import pytest
import torch

from model_store import ModelStore
from scene_graph import InputSpec, batch_graphs
from training.batching import to_tensors
from training.experiment import Prepared, RunResult, prepare_maniac, run
from training.export import EncoderGraph, ProbabilitiesGraph, export_onnx, gnet_contracts
from training.parity import ParityError, check_graphs
from training.recipe import Recipe, recipe_for
from training.train_family import publish_run

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def recipe() -> Recipe:
    return recipe_for("maniac").with_overrides(epochs=1)


@pytest.fixture(scope="module")
def small(data_root: Path, recipe: Recipe) -> Prepared:
    data = prepare_maniac(data_root, recipe)
    windows = {split: ws[:: max(1, len(ws) // 120)] for split, ws in data.windows.items()}
    return replace(data, windows=windows)


@pytest.fixture(scope="module")
def trained(small: Prepared, recipe: Recipe) -> RunResult:
    return run(small, recipe, seed=0, out=None, progress=False)


@pytest.fixture(scope="module")
def published(
    tmp_path_factory: pytest.TempPathFactory,
    small: Prepared,
    trained: RunResult,
    recipe: Recipe,
    data_root: Path,
) -> tuple[ModelStore, Any]:
    store = ModelStore(tmp_path_factory.mktemp("store"))
    manifest, parity = publish_run(
        store, "maniac", small, trained, recipe, 0, data_root, alias="production"
    )
    for key in ("model", "encoder"):  # every exported graph passed the gate, on every window
        assert parity[key].passed and parity[key].windows == len(small.windows["test"])
        assert parity[key].max_abs_diff <= 1e-4
    return store, manifest


def test_published_version_is_complete_and_verified(published: tuple[ModelStore, Any]) -> None:
    store, manifest = published
    found = store.load("maniac")  # production → this version, checksums verified
    assert found.version == manifest.version == 1
    assert {"model.onnx", "encoder.onnx", "model.safetensors", "model.json"} <= set(manifest.files)
    assert manifest.family == "gnet"
    model_onnx = manifest.onnx["model"]
    assert [t["name"] for t in model_onnx["inputs"]] == [
        "x",
        "edge_index",
        "edge_type",
        "graph_sizes",
    ]
    assert model_onnx["inputs"][0] == {
        "name": "x",
        "dtype": "float32",
        "shape": ["num_nodes", InputSpec.model_validate(manifest.input_spec).num_node_features],
    }
    assert [t["shape"] for t in model_onnx["outputs"]] == [["num_graphs", 8]] * 2
    assert [t["name"] for t in model_onnx["outputs"]] == ["recognition_probs", "prediction_probs"]
    assert model_onnx["state"] == []
    assert [t["name"] for t in manifest.onnx["encoder"]["outputs"]] == ["embedding"]
    assert manifest.metrics["onnx_parity"]["graphs"]["encoder"]["passed"] is True
    assert manifest.input_spec["window"] == 4
    assert manifest.classes["recognition"][0] == "chopping"
    assert manifest.data_fingerprint.startswith("sha256:")
    assert manifest.metrics["onnx_parity"]["passed"] is True
    description = json.loads(found.file("model.json").read_text())
    assert description["spec"] == manifest.input_spec


def test_onnx_matches_torch_at_new_sizes(
    published: tuple[ModelStore, Any], small: Prepared, trained: RunResult
) -> None:
    store, _ = published
    found = store.load("maniac")
    model = trained.trained.model
    graphs = batch_graphs([w.graph for w in small.windows["validation"][:37]])
    feeds = {
        "x": graphs.x,
        "edge_index": graphs.edge_index,
        "edge_type": graphs.edge_type,
        "graph_sizes": graphs.graph_sizes,
    }
    x, edge_index, edge_type, batch, num_graphs = to_tensors(graphs)
    with torch.inference_mode():
        out = model(x, edge_index, edge_type, batch, num_graphs)
    session = ort.InferenceSession(str(found.file("model.onnx")))
    recognition, prediction = session.run(None, feeds)
    np.testing.assert_allclose(recognition, out.recognition.exp().numpy(), atol=1e-5)
    assert out.prediction is not None
    np.testing.assert_allclose(prediction, out.prediction.exp().numpy(), atol=1e-5)
    encoder = ort.InferenceSession(str(found.file("encoder.onnx")))
    (embedding,) = encoder.run(None, feeds)
    np.testing.assert_allclose(embedding, out.embedding.numpy(), atol=1e-5)


def test_gate_fails_on_a_disagreeing_onnx(
    tmp_path: Path, small: Prepared, trained: RunResult, recipe: Recipe, data_root: Path
) -> None:
    other = run(small, recipe, seed=1, out=None, progress=False).trained.model

    # Each graph is gated on its own.
    for wrong, file in ((ProbabilitiesGraph, "model.onnx"), (EncoderGraph, "encoder.onnx")):

        def wrong_exporter(
            module: torch.nn.Module,
            example: Any,
            path: Path,
            contract: Any,
            wrong: type[torch.nn.Module] = wrong,
        ) -> dict[str, Any]:
            if isinstance(module, wrong):  # another model's weights under the same name
                module = wrong(other)
            return export_onnx(module, example, path, contract)

        store = ModelStore(tmp_path / f"store-{wrong.__name__}")
        with pytest.raises(ParityError, match=f"^{file} disagrees.*not published"):
            publish_run(
                store, "maniac", small, trained, recipe, 0, data_root, exporter=wrong_exporter
            )
        assert store.models() == [] or store.versions("maniac") == []

    # And the check itself, on the file the wrong exporter writes.
    path = tmp_path / "other.onnx"
    contract, _ = gnet_contracts(other, small.spec, small.classes)
    export_onnx(
        ProbabilitiesGraph(other),
        batch_graphs([small.windows["test"][0].graph] * 2),
        path,
        contract,
    )
    graphs = [w.graph for w in small.windows["test"]]
    report = check_graphs(ProbabilitiesGraph(trained.trained.model), path, contract, graphs)
    assert not report.passed and report.max_abs_diff > 1e-4
