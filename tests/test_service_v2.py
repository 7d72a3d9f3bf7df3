"""The Open Inference Protocol (KServe v2) endpoints, through Triton's own Python client.

The same MANIAC windows go through ``/v1`` (scene-graph JSON) and through
``tritonclient.http`` (tensors featurized here by ``scene_graph``), as JSON
and as binary tensor data; the probabilities must agree.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import tritonclient.http as triton
from tritonclient.utils import InferenceServerException

from model_store import ModelStore
from scene_graph import GraphArrays, InputSpec, Sequence, batch_graphs, featurize_last_window
from tests.service_fixtures import Server, client, error_of, server, trained_store

__all__ = ["client", "server", "trained_store"]


@pytest.fixture(scope="module")
def windows(trained_store: Path, data_root: Path) -> dict[str, Any]:
    from training.data.maniac import load_maniac

    manifest = ModelStore(trained_store).load("maniac").manifest
    spec = InputSpec(**manifest.input_spec)
    demos = load_maniac(data_root)["test"]
    sequences = [
        Sequence(keyframes=list(d.sequence.keyframes[:stop]))
        for d in demos
        for stop in (2, 7, len(d.sequence.keyframes))
    ]
    graph = batch_graphs([featurize_last_window(s, spec) for s in sequences])
    return {"spec": spec, "sequences": sequences, "graph": graph}


@pytest.fixture
def tc(server: Server) -> Any:
    http = triton.InferenceServerClient(server.url.removeprefix("http://"))
    yield http
    http.close()


def _inputs(graph: GraphArrays, binary: bool) -> list[Any]:
    inputs = []
    for name, array, datatype in (
        ("x", graph.x, "FP32"),
        ("edge_index", graph.edge_index, "INT64"),
        ("edge_type", graph.edge_type, "INT64"),
        ("graph_sizes", graph.graph_sizes, "INT64"),
    ):
        tensor = triton.InferInput(name, list(array.shape), datatype)
        tensor.set_data_from_numpy(array, binary_data=binary)
        inputs.append(tensor)
    return inputs


def _v1(client: httpx.Client, sequences: list[Sequence]) -> dict[str, np.ndarray]:
    body = {"instances": [s.model_dump(mode="json") for s in sequences[:64]]}
    results = client.post("/v1/models/maniac/predict/batch", json=body).json()["results"]
    return {
        head: np.array([list(r[head]["probabilities"].values()) for r in results])
        for head in ("recognition", "prediction")
    }


@pytest.mark.parametrize("binary", [False, True], ids=["json", "binary"])
def test_triton_client_matches_v1(
    tc: Any, client: httpx.Client, windows: dict[str, Any], binary: bool
) -> None:
    expected = _v1(client, windows["sequences"])
    assert len(windows["sequences"]) <= 64
    result = tc.infer("maniac", _inputs(windows["graph"], binary))
    for head in ("recognition", "prediction"):
        got = result.as_numpy(f"{head}_probs")
        assert got.dtype == np.float32 and got.shape == expected[head].shape
        np.testing.assert_allclose(got, expected[head], atol=1e-6, rtol=0)
    assert result.get_response()["model_version"] == "1"


def test_triton_client_versions_outputs_and_compression(
    tc: Any, client: httpx.Client, windows: dict[str, Any]
) -> None:
    expected = _v1(client, windows["sequences"])["recognition"]
    for binary_out in (False, True):
        outputs = [triton.InferRequestedOutput("recognition_probs", binary_data=binary_out)]
        result = tc.infer(
            "maniac",
            _inputs(windows["graph"], binary=True),
            model_version="1",
            outputs=outputs,
            request_compression_algorithm="gzip",
            request_id="req-7",
        )
        response = result.get_response()
        assert [o["name"] for o in response["outputs"]] == ["recognition_probs"]
        assert response["id"] == "req-7"
        np.testing.assert_allclose(result.as_numpy("recognition_probs"), expected, atol=1e-6)


def test_triton_client_health_and_metadata(tc: Any, windows: dict[str, Any]) -> None:
    assert tc.is_server_live() and tc.is_server_ready()
    assert tc.is_model_ready("maniac") and tc.is_model_ready("maniac", "1")
    assert not tc.is_model_ready("maniac", "9") and not tc.is_model_ready("nosuch")
    metadata = tc.get_model_metadata("maniac")
    assert metadata["versions"] == ["1"]
    inputs = {i["name"]: (i["datatype"], i["shape"]) for i in metadata["inputs"]}
    assert inputs == {
        "x": ("FP32", [-1, windows["spec"].num_node_features]),
        "edge_index": ("INT64", [2, -1]),
        "edge_type": ("INT64", [-1]),
        "graph_sizes": ("INT64", [-1]),
    }
    outputs = {o["name"]: o["shape"] for o in metadata["outputs"]}
    assert outputs == {"recognition_probs": [-1, 8], "prediction_probs": [-1, 8]}
    assert tc.get_model_metadata("maniac", "1")["versions"] == ["1"]
    assert tc.get_server_metadata()["extensions"] == ["binary_tensor_data", "sequence"]


def test_triton_client_sees_errors_as_messages(tc: Any, windows: dict[str, Any]) -> None:
    with pytest.raises(InferenceServerException) as unknown:
        tc.infer("nosuch", _inputs(windows["graph"], binary=False))
    assert unknown.value.status() == "404" and "nosuch" in str(unknown.value)
    graph = windows["graph"]
    bad = GraphArrays(graph.x, graph.edge_index, graph.edge_type, graph.graph_sizes + 1)
    with pytest.raises(InferenceServerException) as wrong:
        tc.infer("maniac", _inputs(bad, binary=True))
    assert wrong.value.status() == "422" and "sum to N" in str(wrong.value)


def _tensors(graph: GraphArrays) -> list[dict[str, Any]]:
    return [
        {
            "name": "x",
            "datatype": "FP32",
            "shape": list(graph.x.shape),
            "data": graph.x.ravel().tolist(),
        },
        {
            "name": "edge_index",
            "datatype": "INT64",
            "shape": list(graph.edge_index.shape),
            "data": graph.edge_index.tolist(),  # nested, as the shape: accepted too
        },
        {
            "name": "edge_type",
            "datatype": "INT64",
            "shape": list(graph.edge_type.shape),
            "data": graph.edge_type.tolist(),
        },
        {
            "name": "graph_sizes",
            "datatype": "INT64",
            "shape": list(graph.graph_sizes.shape),
            "data": graph.graph_sizes.tolist(),
        },
    ]


def _small(windows: dict[str, Any]) -> GraphArrays:
    return batch_graphs(
        [featurize_last_window(s, windows["spec"]) for s in windows["sequences"][:2]]
    )


def _mutate(tensors: list[dict[str, Any]], index: int, **changes: Any) -> list[dict[str, Any]]:
    copy = [dict(t) for t in tensors]
    copy[index].update(changes)
    return copy


def test_plain_json_infer_with_nested_data(client: httpx.Client, windows: dict[str, Any]) -> None:
    response = client.post("/v2/models/maniac/infer", json={"inputs": _tensors(_small(windows))})
    assert response.status_code == 200, response.text
    outputs = {o["name"]: o for o in response.json()["outputs"]}
    assert outputs["recognition_probs"]["shape"] == [2, 8]
    assert len(outputs["prediction_probs"]["data"]) == 16


def _cases(graph: GraphArrays) -> list[tuple[str, Any, str]]:
    t = _tensors(graph)
    n, f = graph.x.shape
    assert f % 2 == 0, f
    x_nan = graph.x.ravel().tolist()
    x_nan[3] = float("nan")
    x_big = graph.x.ravel().tolist()
    x_big[0] = 1e39  # finite in JSON, infinite as FP32
    far = graph.edge_index.copy()
    far[1, 0] = n
    wrap = [2**63 - 1, 2**63 - 1, n + 2]  # sums to n in int64 arithmetic
    cross = graph.edge_index.copy()
    cross[:, 0] = [0, n - 1]  # first node of graph 0 to last node of graph 1
    return [
        ("nan", {"inputs": _mutate(t, 0, data=x_nan)}, "inputs[0].data"),
        ("overflow", {"inputs": _mutate(t, 0, data=x_big)}, "inputs[0].data"),
        ("extreme", {"inputs": _mutate(t, 0, data=[3e38] * graph.x.size)}, "inputs"),
        ("dtype", {"inputs": _mutate(t, 0, datatype="FP64")}, "inputs[0].datatype"),
        ("int as float", {"inputs": _mutate(t, 2, data=[0.5] * graph.num_edges)}, "inputs[2].data"),
        # The same values laid out with twice the rows and half the features.
        ("features", {"inputs": _mutate(t, 0, shape=[n * 2, f // 2])}, "inputs[0].shape"),
        ("rank", {"inputs": _mutate(t, 3, shape=[1, 2])}, "inputs[3].shape"),
        ("count", {"inputs": _mutate(t, 2, data=[0])}, "inputs[2].data"),
        ("edge range", {"inputs": _mutate(t, 1, data=far.tolist())}, "inputs[1].data"),
        ("type range", {"inputs": _mutate(t, 2, data=[99] * graph.num_edges)}, "inputs[2].data"),
        ("sizes sum", {"inputs": _mutate(t, 3, data=[1, 1])}, "inputs[3].data"),
        ("empty graph", {"inputs": _mutate(t, 3, data=[0, n])}, "inputs[3].data"),
        ("wrapping sum", {"inputs": _mutate(t, 3, shape=[3], data=wrap)}, "inputs[3].data"),
        ("cross edge", {"inputs": _mutate(t, 1, data=cross.tolist())}, "inputs[1].data"),
        ("missing", {"inputs": t[:3]}, "inputs"),
        ("twice", {"inputs": [*t, t[0]]}, "inputs[4]"),
        ("unknown input", {"inputs": [*t, {**t[0], "name": "y"}]}, "inputs[4].name"),
        ("no data", {"inputs": _mutate(t, 0, data=None)}, "inputs[0]"),
        ("output", {"inputs": t, "outputs": [{"name": "logits"}]}, "outputs[0].name"),
        ("schema", {"inputs": "x"}, "inputs"),
        (
            "binary size",
            {"inputs": _mutate(t, 3, data=None, parameters={"binary_data_size": 3})},
            "inputs[3].parameters.binary_data_size",
        ),
    ]


def test_invalid_tensors_answer_422_naming_the_field(
    client: httpx.Client, windows: dict[str, Any]
) -> None:
    failures = []
    for label, body, field in _cases(_small(windows)):
        raw = json.dumps(body).encode()  # NaN goes out as the literal NaN
        response = client.post("/v2/models/maniac/infer", content=raw)
        detail = error_of(response)
        if (response.status_code, detail["field"]) != (422, field):
            failures.append((label, response.status_code, detail))
    assert not failures, failures


def test_binary_framing_errors(client: httpx.Client, windows: dict[str, Any]) -> None:
    graph = _small(windows)
    header = {"inputs": _tensors(graph)}
    header["inputs"][3] = {
        "name": "graph_sizes",
        "datatype": "INT64",
        "shape": [2],
        "parameters": {"binary_data_size": 16},
    }
    head = json.dumps(header).encode()
    raw = graph.graph_sizes.astype("<i8").tobytes()
    ok = client.post(
        "/v2/models/maniac/infer",
        content=head + raw,
        headers={"Inference-Header-Content-Length": str(len(head))},
    )
    assert ok.status_code == 200, ok.text
    short = client.post(
        "/v2/models/maniac/infer",
        content=head + raw[:8],
        headers={"Inference-Header-Content-Length": str(len(head))},
    )
    assert error_of(short)["field"] == "inputs[3]"
    extra = client.post(
        "/v2/models/maniac/infer",
        content=head + raw + b"xx",
        headers={"Inference-Header-Content-Length": str(len(head))},
    )
    assert error_of(extra)["field"] == "body"
    length = client.post(
        "/v2/models/maniac/infer",
        content=head,
        headers={"Inference-Header-Content-Length": "999999"},
    )
    assert error_of(length)["field"] == "Inference-Header-Content-Length"
    encoding = client.post(
        "/v2/models/maniac/infer", content=head, headers={"Content-Encoding": "br"}
    )
    assert encoding.status_code == 415 and error_of(encoding)["allowed"] == [
        "identity",
        "gzip",
        "deflate",
    ]
