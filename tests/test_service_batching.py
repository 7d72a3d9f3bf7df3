"""Micro-batching of concurrent /predict requests: the same answers as one at a time,
batches bounded by GNET_MICRO_BATCH_MAX, a bad window failing only its own request."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

import service.batching
from model_store import ModelStore
from scene_graph import (
    FeaturizationError,
    Sequence,
    batch_graphs,
    featurize_last_window,
)
from scene_graph.contract import HEAD_OUTPUTS
from service.batching import MicroBatcher
from service.predictors import WindowedPredictor
from service.runtime import LoadedModel, load_model
from service.settings import Settings
from tests.service_fixtures import (
    error_of,
    evaluate_offline,
    head_probabilities,
    in_process_client,
    trained_store,
    window_request,
)

__all__ = ["trained_store"]

DOG = {"keyframes": [{"nodes": [{"id": 1, "label": "Dog"}]}]}


@pytest.fixture(scope="module")
def offline(trained_store: Path, data_root: Path) -> dict[str, Any]:
    return evaluate_offline(trained_store, data_root)


@pytest.fixture
def batch_sizes(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The number of windows of every micro-batch run, in order."""
    sizes: list[int] = []
    real = service.batching.run_together

    def counting(model: LoadedModel, graphs: Any) -> Any:
        sizes.append(len(graphs))
        return real(model, graphs)

    monkeypatch.setattr(service.batching, "run_together", counting)
    return sizes


async def _answers(settings: Settings, bodies: list[dict[str, Any]]) -> list[httpx.Response]:
    """All ``bodies`` posted to /predict at once, against an in-process app (whose
    in-flight limits are raised to let them all in at once: admission is not tested here)."""
    admitted = {"max_inflight": 1000, "caller_max_inflight": 1000}
    async with in_process_client(settings.model_copy(update=admitted)) as client:
        url = "/v1/models/maniac/predict"
        return list(await asyncio.gather(*(client.post(url, json=b) for b in bodies)))


def test_concurrent_requests_are_batched_and_equal_the_offline_evaluation(
    trained_store: Path, offline: dict[str, Any], batch_sizes: list[int]
) -> None:
    picked = list(range(0, len(offline["windows"]), 3))
    bodies = [window_request(offline, i) for i in picked]
    middle = len(bodies) // 2
    bodies.insert(middle, DOG)
    settings = Settings(
        store=trained_store, reload_interval_s=0.05, micro_batch_max=8, micro_batch_wait_ms=5
    )
    responses = asyncio.run(_answers(settings, bodies))
    assert max(batch_sizes) > 1 and max(batch_sizes) <= 8
    assert sum(batch_sizes) == len(bodies) - 1  # every window ran once; the bad one never queued
    dog = responses.pop(middle)
    assert dog.status_code == 422 and error_of(dog)["code"] == "invalid_graph"
    classes = offline["classes"]
    for i, response in zip(picked, responses, strict=True):
        assert response.status_code == 200, response.text
        for head in ("recognition", "prediction"):
            got = head_probabilities(response.json(), head, classes[head])
            np.testing.assert_allclose(got, offline["probabilities"][head][i], atol=1e-5, rtol=0)
            assert response.json()[head]["label"] == classes[head][int(np.argmax(got))]


def test_batched_and_unbatched_answers_are_the_same(
    trained_store: Path, offline: dict[str, Any], batch_sizes: list[int]
) -> None:
    bodies = [window_request(offline, i) for i in range(0, len(offline["windows"]), 11)]
    base = Settings(store=trained_store, reload_interval_s=0.05)
    batched = asyncio.run(_answers(base.model_copy(update={"micro_batch_wait_ms": 5}), bodies))
    assert max(batch_sizes) > 1
    del batch_sizes[:]
    alone = asyncio.run(_answers(base.model_copy(update={"micro_batch": False}), bodies))
    assert batch_sizes == [1] * len(bodies)  # unbatched: the same path, in batches of one
    for one, other in zip(batched, alone, strict=True):
        a, b = one.json(), other.json()
        for head in ("recognition", "prediction"):
            assert a[head]["label"] == b[head]["label"]
            for name, p in a[head]["probabilities"].items():
                assert p == pytest.approx(b[head]["probabilities"][name], abs=1e-6)


def test_batches_respect_the_limit_and_the_wait(
    trained_store: Path, offline: dict[str, Any], batch_sizes: list[int]
) -> None:
    store = ModelStore(trained_store)
    model = load_model(store, "maniac", store.load("maniac").version, threads=1)
    sequences = [Sequence.model_validate(window_request(offline, i)) for i in range(10)]

    async def run(batcher: MicroBatcher, chosen: list[Sequence]) -> list[Any]:
        try:
            return list(await asyncio.gather(*(batcher.predict(model, s) for s in chosen)))
        finally:
            batcher.close()

    rows = asyncio.run(run(MicroBatcher(max_batch=4, wait_s=0.01), sequences))
    assert max(batch_sizes) == 4 and sum(batch_sizes) == 10
    for sequence, row in zip(sequences, rows, strict=True):
        alone = model.predict_windows([featurize_last_window(sequence, model.graph_spec)])
        for head, p in alone.items():
            np.testing.assert_allclose(row[head], p[0], atol=1e-6, rtol=0)
    del batch_sizes[:]
    asyncio.run(run(MicroBatcher(max_batch=4, wait_s=0), sequences[:1]))
    assert batch_sizes == [1]  # no wait: a lone request goes at once, alone
    with pytest.raises(FeaturizationError, match="Dog"):
        asyncio.run(run(MicroBatcher(4, 0), [Sequence.model_validate(DOG)]))


def test_large_batches_run_in_chunks_with_the_same_results(
    trained_store: Path, offline: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``predict_windows`` splits 23 windows into calls of 5 (5, 5, 5, 5, 3): the
    probabilities equal one call over all 23."""
    store = ModelStore(trained_store)
    model = load_model(store, "maniac", store.load("maniac").version, threads=1, chunk=5)
    graphs = [
        featurize_last_window(Sequence.model_validate(window_request(offline, i)), model.graph_spec)
        for i in range(23)
    ]
    whole = model.run(batch_graphs(graphs).feeds())
    calls: list[int] = []
    predictor = model.predictor
    assert isinstance(predictor, WindowedPredictor)
    real = predictor.session

    class Counted:
        def run(self, names: list[str], feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
            calls.append(len(feeds["graph_sizes"]))
            return list(real.run(names, feeds))

    monkeypatch.setattr(predictor, "session", Counted())
    chunked = model.predict_windows(graphs)
    assert calls == [5, 5, 5, 5, 3]
    for head, output in HEAD_OUTPUTS.items():
        p = whole[output]
        assert chunked[head].shape == p.shape
        np.testing.assert_allclose(chunked[head], p, atol=1e-6, rtol=0)
