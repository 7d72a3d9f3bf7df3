"""The /v1 API against a real ``gnet serve`` process and a model trained by ``gnet train``.

The central check: the probabilities the service returns for real MANIAC
windows equal the offline evaluation of the same published model (torch,
``training.evaluate.predict`` on ``make_windows``), to 1e-5.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from scene_graph import featurize_window
from tests.service_fixtures import (
    TOKEN,
    Server,
    assert_batches_match_offline,
    client,
    error_of,
    evaluate_offline,
    server,
    trained_store,
)
from tests.service_fixtures import head_probabilities as _probs
from tests.service_fixtures import window_request as _request

__all__ = ["client", "server", "trained_store"]


@pytest.fixture(scope="module")
def offline(trained_store: Path, data_root: Path) -> dict[str, Any]:
    """The published MANIAC model evaluated offline on every test window."""
    return evaluate_offline(trained_store, data_root)


def test_predict_matches_offline_evaluation(client: httpx.Client, offline: dict[str, Any]) -> None:
    classes = offline["classes"]
    picked = range(0, len(offline["windows"]), 23)
    latencies = []
    for i in picked:
        started = time.perf_counter()
        response = client.post("/v1/models/maniac/predict", json=_request(offline, i))
        latencies.append(time.perf_counter() - started)
        assert response.status_code == 200, response.text
        body = response.json()
        assert (body["model"], body["version"]) == ("maniac", offline["version"])
        for head in ("recognition", "prediction"):
            got = _probs(body, head, classes[head])
            want = offline["probabilities"][head][i]
            np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)
            assert body[head]["label"] == classes[head][int(np.argmax(got))]
    print(f"\nsingle predict over HTTP: median {1000 * np.median(latencies):.1f} ms")


def test_batch_matches_offline_evaluation_in_one_call(
    client: httpx.Client, offline: dict[str, Any]
) -> None:
    assert_batches_match_offline(client, offline)


def test_short_sequence_is_merged_as_given(client: httpx.Client, offline: dict[str, Any]) -> None:
    """Fewer than W keyframes: the offline model on the same short window agrees."""
    from training.data.windows import Window
    from training.evaluate import predict

    sequence = offline["sequences"][3].sequence
    for count in (1, 2, 3):
        keyframes = sequence.keyframes[:count]
        graph = featurize_window(keyframes, offline["spec"])
        window = Window(graph, 0, 0, 0, 0, count, len(sequence.keyframes))
        want = predict(offline["model"], [window]).probabilities
        body = {"keyframes": [k.model_dump(mode="json") for k in keyframes]}
        response = client.post("/v1/models/maniac/predict", json=body)
        assert response.status_code == 200, response.text
        for head in ("recognition", "prediction"):
            got = _probs(response.json(), head, offline["classes"][head])
            np.testing.assert_allclose(got, want[head][0], atol=1e-5, rtol=0)


def test_recognition_only_model_has_no_prediction(client: httpx.Client) -> None:
    body = {
        "keyframes": [
            {
                "nodes": [{"id": 0, "label": "3"}, {"id": 1, "label": "7"}],
                "edges": [{"source": 0, "target": 1, "relation": "adjacent"}],
            }
        ]
    }
    response = client.post("/v1/models/msrc9/predict", json=body)
    assert response.status_code == 200, response.text
    result = response.json()
    assert result["model"] == "msrc9" and result["prediction"] is None
    assert abs(sum(result["recognition"]["probabilities"].values()) - 1) < 1e-4
    v2 = client.get("/v2/models/msrc9").json()
    assert [o["name"] for o in v2["outputs"]] == ["recognition_probs"]


def test_embed_returns_the_encoder_embedding(client: httpx.Client, offline: dict[str, Any]) -> None:
    response = client.post("/v1/models/maniac/embed", json=_request(offline, 5))
    assert response.status_code == 200, response.text
    embedding = response.json()["embedding"]
    info = client.get("/v1/models/maniac").json()
    assert len(embedding) > 1 and info["serving"] == response.json()["version"]
    assert all(np.isfinite(embedding))


def test_models_listing_and_detail(client: httpx.Client, offline: dict[str, Any]) -> None:
    listing = client.get("/v1/models").json()
    assert [m["name"] for m in listing["models"]] == ["maniac", "msrc9"]
    maniac = client.get("/v1/models/maniac").json()
    assert maniac["serving"] == offline["version"] and maniac["ready"]
    assert maniac["aliases"] == {"production": offline["version"]}
    assert maniac["input_spec"]["window"] == 4
    assert "Hand" in maniac["input_spec"]["object_labels"]
    assert maniac["input_spec"]["relations"] == ["touching"]
    assert maniac["classes"] == offline["classes"]
    (version,) = maniac["versions"]
    assert version["aliases"] == ["production"] and version["loaded"]
    assert version["metrics"]["onnx_parity"]["passed"] is True
    assert client.get("/v1/models/msrc9").json()["classes"].keys() == {"recognition"}


def test_version_and_alias_selection(client: httpx.Client, offline: dict[str, Any]) -> None:
    body = _request(offline, 0)
    v = offline["version"]
    for query in (f"version={v}", "alias=production", "alias=latest"):
        response = client.post(f"/v1/models/maniac/predict?{query}", json=body)
        assert response.status_code == 200 and response.json()["version"] == v
    missing = client.post("/v1/models/maniac/predict?version=99", json=body)
    assert missing.status_code == 404 and error_of(missing)["field"] == "version"
    assert error_of(missing)["allowed"] == [str(v)]
    alias = client.post("/v1/models/maniac/predict?alias=staging", json=body)
    assert alias.status_code == 404 and error_of(alias)["allowed"] == ["production", "latest"]
    both = client.post(f"/v1/models/maniac/predict?version={v}&alias=production", json=body)
    assert both.status_code == 422


def test_request_id_is_returned_and_honoured(client: httpx.Client, server: Server) -> None:
    fresh = client.get("/healthz")
    assert fresh.status_code == 200 and len(fresh.headers["x-request-id"]) == 32
    mine = client.get("/v1/models", headers={"X-Request-ID": "trace-abc.123"})
    assert mine.headers["x-request-id"] == "trace-abc.123"
    server.wait_for_log(
        lambda line: line.get("request_id") == "trace-abc.123" and line.get("status") == 200, 5
    )
    bogus = client.get("/healthz", headers={"X-Request-ID": "no spaces allowed"})
    assert bogus.headers["x-request-id"] != "no spaces allowed"


def test_health_readiness_and_metrics(client: httpx.Client, server: Server) -> None:
    assert client.get("/healthz").json() == {"status": "alive"}
    ready = client.get("/readyz").json()
    assert ready["status"] == "ready" and set(ready["models"]) == {"maniac", "msrc9"}
    client.post("/v1/models/maniac/predict", json={"keyframes": [{"nodes": []}]})
    metrics = client.get("/metrics")
    assert metrics.headers["content-type"].startswith("text/plain")
    text = metrics.text
    assert 'gnet_model_loads_total{model="maniac",outcome="loaded",version="1"} 1.0' in text
    assert "gnet_ready 1.0" in text
    assert 'route="/v1/models/{name}/predict",status="200",version="1"' in text
    assert 'route="/v1/models/{name}/predict",status="422",version="1"' in text
    assert "gnet_request_duration_seconds_bucket" in text
    print(f"\nserver ready {server.ready_after:.1f} s after start")


def test_serving_process_never_loads_torch(client: httpx.Client, server: Server) -> None:
    """The uvicorn process's memory maps: no libtorch, no torch_geometric, no training code."""
    client.post(
        "/v1/models/maniac/predict", json={"keyframes": [{"nodes": [{"id": 1, "label": "Hand"}]}]}
    )
    maps = Path(f"/proc/{server.proc.pid}/maps").read_text()
    assert "onnxruntime" in maps  # the check sees shared libraries at all
    assert "libtorch" not in maps and "torch/lib" not in maps


def _keyframe(*labels: str, edges: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    return {
        "nodes": [{"id": i, "label": label} for i, label in enumerate(labels)],
        "edges": edges or [],
    }


@pytest.mark.parametrize(
    ("body", "status", "code", "field"),
    [
        (
            {"keyframes": [_keyframe("Hand", "Dog")]},
            422,
            "invalid_graph",
            "keyframes[0].nodes[1].label",
        ),
        (
            {
                "keyframes": [
                    _keyframe("Hand", "Box", edges=[{"source": 0, "target": 1, "relation": "near"}])
                ]
            },
            422,
            "invalid_graph",
            "keyframes[0].edges[0].relation",
        ),
        (
            {
                "keyframes": [
                    _keyframe("Hand", edges=[{"source": 0, "target": 7, "relation": "touching"}])
                ]
            },
            422,
            "invalid_request",
            "keyframes[0].edges[0].target",
        ),
        (
            {"keyframes": [{"nodes": [{"id": 1, "label": "Hand"}, {"id": 1, "label": "Box"}]}]},
            422,
            "invalid_request",
            "keyframes[0].nodes",
        ),
        ({"keyframes": []}, 422, "invalid_request", "keyframes"),
        ({}, 422, "invalid_request", "keyframes"),
        ({"keyframes": [_keyframe("Hand")], "extra": 1}, 422, "invalid_request", "extra"),
        (
            {"keyframes": [{"nodes": [{"id": -1, "label": "Hand"}]}]},
            422,
            "invalid_request",
            "keyframes[0].nodes[0].id",
        ),
        ({"keyframes": [{"nodes": []}]}, 422, "invalid_graph", "keyframes"),
        ({"keyframes": [_keyframe("Hand")] * 257}, 422, "limit_exceeded", "keyframes"),
        ({"keyframes": [_keyframe(*["Hand"] * 257)]}, 422, "limit_exceeded", "keyframes[0].nodes"),
    ],
)
def test_invalid_scene_graphs_answer_422_naming_the_field(
    client: httpx.Client, body: dict[str, Any], status: int, code: str, field: str
) -> None:
    response = client.post("/v1/models/maniac/predict", json=body)
    assert response.status_code == status, response.text
    detail = error_of(response)
    assert (detail["code"], detail["field"]) == (code, field)


def test_unknown_label_lists_the_allowed_ones(client: httpx.Client) -> None:
    response = client.post("/v1/models/maniac/predict", json={"keyframes": [_keyframe("Dog")]})
    detail = error_of(response)
    assert "'Dog'" in detail["message"] and "Hand" in detail["allowed"]
    relation = client.post(
        "/v1/models/maniac/predict",
        json={
            "keyframes": [
                _keyframe("Hand", "Box", edges=[{"source": 0, "target": 1, "relation": "near"}])
            ]
        },
    )
    assert error_of(relation)["allowed"] == ["touching", "no_connection"]


def test_batch_errors_name_the_instance(client: httpx.Client) -> None:
    good = {"keyframes": [_keyframe("Hand", "Box")]}
    bad = {"keyframes": [_keyframe("Hand"), _keyframe("Dog")]}
    response = client.post("/v1/models/maniac/predict/batch", json={"instances": [good, bad]})
    assert error_of(response)["field"] == "instances[1].keyframes[1].nodes[0].label"
    empty = client.post("/v1/models/maniac/predict/batch", json={"instances": []})
    assert empty.status_code == 422 and error_of(empty)["field"] == "instances"
    many = client.post("/v1/models/maniac/predict/batch", json={"instances": [good] * 65})
    assert error_of(many)["code"] == "limit_exceeded"


def test_malformed_json_and_wrong_methods_and_paths(client: httpx.Client) -> None:
    broken = client.post(
        "/v1/models/maniac/predict",
        content=b"{not json",
        headers={"content-type": "application/json"},
    )
    assert broken.status_code == 422 and error_of(broken)["field"] == "body"
    assert error_of(client.delete("/v1/models"))["status"] == 405
    assert error_of(client.get("/v1/models/maniac/predict"))["status"] == 405
    assert error_of(client.get("/nowhere"))["code"] == "not_found"
    unknown = client.post("/v1/models/nosuch/predict", json={"keyframes": [_keyframe("Hand")]})
    assert unknown.status_code == 404
    assert error_of(unknown)["allowed"] == ["maniac", "msrc9"]


def test_body_over_the_limit_is_413(client: httpx.Client) -> None:
    big = b'{"keyframes": [' + b" " * (1 << 20) + b"]}"
    response = client.post(
        "/v1/models/maniac/predict", content=big, headers={"content-type": "application/json"}
    )
    assert response.status_code == 413 and error_of(response)["code"] == "body_too_large"

    def chunks() -> Any:  # no Content-Length: cut off while streaming
        yield b'{"keyframes": ['
        for _ in range(20):
            yield b" " * 65536
        yield b"]}"

    streamed = client.post(
        "/v1/models/maniac/predict", content=chunks(), headers={"content-type": "application/json"}
    )
    assert streamed.status_code == 413 and error_of(streamed)["code"] == "body_too_large"


def test_admin_needs_the_right_token(client: httpx.Client) -> None:
    url = "/v1/models/maniac/aliases/staging"
    missing = client.put(url, json={"version": 1})
    assert missing.status_code == 401 and missing.headers["www-authenticate"] == "Bearer"
    error_of(missing)
    wrong = client.put(url, json={"version": 1}, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401 and error_of(wrong)["code"] == "unauthorized"
    auth = {"Authorization": f"Bearer {TOKEN}"}
    latest = client.put("/v1/models/maniac/aliases/latest", json={"version": 1}, headers=auth)
    assert latest.status_code == 422 and error_of(latest)["field"] == "alias"
    digits = client.put("/v1/models/maniac/aliases/123", json={"version": 1}, headers=auth)
    assert digits.status_code == 422
    absent = client.put(url, json={"version": 42}, headers=auth)
    assert absent.status_code == 404 and error_of(absent)["field"] == "version"
    assert client.get("/v1/models/maniac").json()["aliases"] == {"production": 1}
