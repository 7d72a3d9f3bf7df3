"""What a served model says after every keyframe of labelled sequences: offline or over HTTP.

Both ways answer through the path a client's request takes, never a training
model: offline, :func:`service.runtime.load_model` (the store verifies the
version, onnxruntime runs its graphs) and its predictor's step fold, which by
construction equals ``predict_sequences`` on each prefix (what ``POST
/v1/models/{name}/predict`` runs); with ``--url``, that very endpoint of a
running server, once per prefix. Each gives, per sequence, both heads' class
index after every keyframe, in the model's class order: the class the service
answers (for a model answering in segments, the recognition head's is the
decoded action), and for such a model the keyframe its segment began at
(``since``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from scene_graph import Sequence
from scene_graph.contract import SEGMENT_OUTPUT

Steps = dict[str, np.ndarray]
"""Head → class index after each keyframe [T]; ``since`` → the segment's first keyframe
after each keyframe [T], for a model answering in segments."""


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


def _steps(answers: Iterable[dict[str, int]]) -> Steps:
    """Head (and ``since``) → indices from each keyframe's answer; a model with one head
    answers for the prediction head with its recognition, as ``gnet train`` scores it."""
    rows = list(answers)
    out = {key: np.array([r[key] for r in rows], dtype=np.int64) for key in rows[0]}
    out.setdefault("prediction", out["recognition"])
    return out


def _offline_row(probabilities: dict[str, np.ndarray]) -> dict[str, int]:
    row = {h: int(np.argmax(p)) for h, p in probabilities.items() if h != SEGMENT_OUTPUT}
    segment = probabilities.get(SEGMENT_OUTPUT)
    if segment is not None:  # the decoded answer, as the service gives it
        row["recognition"], row["since"] = int(segment[0]), int(segment[1])
    return row


def _http_row(reply: dict[str, Any], classes: dict[str, list[str]]) -> dict[str, int]:
    row = {h: names.index(reply[h]["label"]) for h, names in classes.items() if reply.get(h)}
    if reply.get("segment"):
        row["since"] = int(reply["segment"]["since"])
    return row


def segments_of(steps: Steps, classes: list[str]) -> list[dict[str, Any]] | None:
    """The segments a stream of answers declared, as the service declares them: one begins
    at each new ``since``, the one before ending the keyframe before it."""
    if "since" not in steps:
        return None
    out: list[dict[str, Any]] = []
    for t, (action, since) in enumerate(zip(steps["recognition"], steps["since"], strict=True)):
        if not out or since != out[-1]["start"]:
            if out:
                out[-1]["end"] = int(since) - 1
            out.append({"action": classes[int(action)], "start": int(since), "end": t})
        out[-1]["action"], out[-1]["end"] = classes[int(action)], t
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
            rows.append(_offline_row(result.probabilities))
            state = result.state
        return _steps(rows)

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
            rows.append(_http_row(reply, classes))
        return _steps(rows)

    return Served(
        name,
        int(chosen),
        meta["family"],
        classes,
        list(spec.get("object_labels", [])),
        list(spec.get("relations", [])) + list(spec.get("null_relations", [])),
        answer,
    )
