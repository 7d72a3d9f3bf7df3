"""What a served model says after every keyframe of labelled sequences: offline or over HTTP.

Both ways answer through the path a client's request takes, never a training
model: offline, :func:`service.runtime.load_model` (the store verifies the
version, onnxruntime runs its graphs) and its predictor's step fold, which by
construction equals ``predict_sequences`` on each prefix (what ``POST
/v1/models/{name}/predict`` runs); with ``--url``, that very endpoint of a
running server, once per prefix. Each gives, per sequence, both heads' class
index after every keyframe, in the model's class order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from scene_graph import Sequence

Steps = dict[str, np.ndarray]
"""Head → class index after each keyframe [T]."""


@dataclass(frozen=True)
class Served:
    """A model as the scorer sees it: its identity, vocabulary and a way to answer."""

    name: str
    version: int
    family: str
    classes: dict[str, list[str]]
    object_labels: list[str]
    relations: list[str]
    answer: Callable[[Sequence], Steps]


def _steps(classes: dict[str, list[str]], answers: Iterable[dict[str, Any]]) -> Steps:
    """Head → indices from per-keyframe probabilities or labels; a model with one head answers
    for the prediction head with its recognition, as ``gnet train`` scores such a model."""
    rows = list(answers)
    out = {
        head: np.array([int(np.argmax(r[head])) for r in rows], dtype=np.int64)
        for head in classes
        if head in rows[0]
    }
    out.setdefault("prediction", out["recognition"])
    return out


def offline(store: Any, name: str, version: int | None, alias: str | None) -> Served:
    """A stored version, loaded exactly as ``gnet serve`` loads it."""
    from service.runtime import load_model

    found = store.resolve(name, version, alias)
    model = load_model(store, name, found.version, threads=1)
    predictor = model.predictor

    def answer(sequence: Sequence) -> Steps:
        state, rows = predictor.initial_state(), []
        for keyframe in sequence.keyframes:
            (result,) = predictor.run([predictor.prepare(state, keyframe)])
            rows.append(result.probabilities)
            state = result.state
        return _steps(model.classes, rows)

    spec = model.spec
    relations = list(spec.relations) + list(spec.null_relations)
    return Served(
        name,
        model.version,
        model.family,
        model.classes,
        list(spec.object_labels),
        relations,
        answer,
    )


def over_http(
    url: str, name: str, version: int | None, alias: str | None, api_key: str | None = None
) -> Served:
    """A model of a running server: ``POST /v1/models/{name}/predict`` on every prefix
    (with ``X-API-Key`` where the server names its callers by key)."""
    import httpx

    headers = {"X-API-Key": api_key} if api_key else {}
    http = httpx.Client(base_url=url.rstrip("/"), timeout=60.0, headers=headers)
    params = {k: v for k, v in (("version", version), ("alias", alias)) if v is not None}

    def get(path: str) -> httpx.Response:
        try:
            return http.get(path)
        except httpx.TransportError as error:  # a wrong --url is bad input, not a crash
            raise LookupError(f"{url}: cannot reach the server: {error}") from None

    def predict(body: dict[str, Any]) -> dict[str, Any]:
        try:
            response = http.post(f"/v1/models/{name}/predict", json=body, params=params)
        except httpx.TransportError as error:
            raise LookupError(f"{url}: cannot reach the server: {error}") from None
        if response.status_code != 200:
            raise LookupError(f"{url}: /v1/models/{name}/predict: {response.text[:300]}")
        reply: dict[str, Any] = response.json()
        return reply

    info = get(f"/v1/models/{name}")
    if info.status_code != 200:
        raise LookupError(f"{url}: no model {name!r} served ({info.status_code})")
    versions = {v["version"]: v for v in info.json()["versions"]}
    chosen = version if version is not None else info.json()["aliases"].get(alias or "", None)
    chosen = chosen if chosen is not None else info.json()["serving"]
    if chosen not in versions:
        raise LookupError(f"{url}: {name} has no version {chosen}")
    meta = versions[chosen]
    classes: dict[str, list[str]] = meta["classes"]
    spec = meta.get("input_spec") or {}

    def answer(sequence: Sequence) -> Steps:
        keyframes = sequence.model_dump(mode="json")["keyframes"]
        rows = []
        for t in range(1, len(keyframes) + 1):
            reply = predict({"keyframes": keyframes[:t]})
            rows.append(
                {
                    head: [reply[head]["probabilities"][c] for c in names]
                    for head, names in classes.items()
                    if reply.get(head)
                }
            )
        return _steps(classes, rows)

    return Served(
        name,
        int(chosen),
        meta["family"],
        classes,
        list(spec.get("object_labels", [])),
        list(spec.get("relations", [])) + list(spec.get("null_relations", [])),
        answer,
    )
