"""The segment model (``--models segments``) from fit to answer: the decoder stored in the
spec, a real ``gnet serve`` answering its segments over v1 REST, the WebSocket, v2 REST and
gRPC, each equal to ``/predict`` on every prefix of a chained stream and to the decoder's
own fold of the probabilities; a token resumes the segment; four versions of the model
share the default memory budget.

The recipe is the one ``gnet cv`` scores (30 trees of leaf 5), fit on the fixed split's
training demos: the size and footprint tested are the real ones.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from gnet_cli import main
from model_store import ModelStore
from scene_graph import Sequence
from scene_graph.segment_chain import chain_featurizer
from scene_graph.segments import SegmentDecoder
from tests.sequence_transports import (
    keyframes_of,
    max_difference,
    predict_prefixes,
    stream_grpc,
    stream_rest,
    stream_v2_http,
    stream_websocket,
)
from tests.service_fixtures import Server
from training.data.maniac import ACTIONS, load_maniac
from training.families.chain import CHAIN_DEFAULT, chain_spec, fit, publish_chain, step_classes
from training.families.segments import SEGMENT_OPTIONS
from training.streams.chained import chain_demos

pytestmark = pytest.mark.slow
CLASSES = list(ACTIONS)
HEADS = {"recognition": CLASSES, "prediction": CLASSES}
MB = 2**20


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> dict[str, Any]:
    sequences = load_maniac(data_root)
    recipe = CHAIN_DEFAULT.with_overrides(**SEGMENT_OPTIONS)
    trained = fit(recipe, chain_spec(recipe), CLASSES, sequences["training"], seed=0)
    store = ModelStore(tmp_path_factory.mktemp("segment-store"))
    report = tmp_path_factory.mktemp("segment-report")
    manifests = [
        publish_chain(
            store, "segments", trained, sequences, {"splits": {}}, data_root, report, alias=alias
        )[0]
        for alias in ("production", None, None, None)
    ]
    by_action: dict[str, Any] = {}
    for demo in sequences["test"]:
        by_action.setdefault(demo.label, demo)
    picked = list(by_action.values())
    streams = [
        chain_demos("carried-0", picked[:3], "carried", ("Hand", "Arm", "Body")),
        chain_demos("cut-1", picked[3:6], "cut", ("Hand", "Arm", "Body")),
    ]
    return {
        "trained": trained,
        "store": store,
        "manifests": manifests,
        "streams": streams,
        "test": sequences["test"],
        "picked": [d.name for d in picked[:3]],
    }


@pytest.fixture(scope="module")
def server(setup: dict[str, Any]) -> Iterator[Server]:
    server = Server(setup["store"].root)  # the default GNET_MODEL_MEMORY_MB
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def client(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=60) as http:
        yield http


def _same(got: list[dict[str, np.ndarray]], want: list[dict[str, np.ndarray]]) -> None:
    assert max_difference(got, want) <= 1e-5
    for t, (g, w) in enumerate(zip(got, want, strict=True)):
        assert list(g["segment"]) == list(w["segment"]), t


def test_the_fading_chains_forests_draw_a_tenth_of_their_features_the_segment_s_its_root(
    setup: dict[str, Any],
) -> None:
    forests = setup["trained"].forests
    assert forests.segment is not None and forests.segment.max_features == "sqrt"
    assert {f.max_features for f in forests.forests.values()} == {0.1}
    split = forests.stream_features
    assert forests.forests["recognition"].n_features_in_ == split
    assert forests.segment.n_features_in_ == setup["trained"].featurizer.num_features - split


def test_the_decoder_is_stored_with_the_model_and_described_by_v2(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    manifest = setup["manifests"][0]
    assert manifest.family == "chain"
    stored = {
        "switch_cost": 0.4,
        "floor": 0.02,
        "rule": "margin",
        "settle_keyframes": 3,
        "settle_cost": 1.0,
        "young_keyframes": 4,
        "reliability_floor": 0.4,
    }
    segments = dict(manifest.input_spec["segments"])
    table = segments.pop("young_reliability")
    assert segments == stored
    assert table == setup["trained"].spec.segments.young_reliability
    assert np.array(table).shape == (len(CLASSES), 4)
    rule = manifest.input_spec["segment_chain"]
    assert (rule["min_one_way"], rule["min_handless"]) == (4, 2)
    described = client.get("/v2/models/segments").json()["parameters"]["segments"]
    assert (described["switch_cost"], described["rule"]) == (0.4, "margin")
    assert (described["settle_keyframes"], described["settle_cost"]) == (3, 1.0)
    assert (described["young_keyframes"], described["reliability_floor"]) == (4, 0.4)
    assert described["young_reliability"] == table
    assert described["output"] == "segment" and described["datatype"] == "INT64"
    assert described["columns"] == ["action", "since", "ended_action", "ended_start", "ended_end"]


def test_every_transport_answers_the_segments_of_predict_on_every_prefix(
    setup: dict[str, Any], server: Server, client: httpx.Client
) -> None:
    grpc = server.wait_for_log(lambda line: line.get("event") == "listening", 5)["grpc_port"]
    for i, stream in enumerate(setup["streams"]):
        demo = stream.sequence
        want = predict_prefixes(client, "segments", demo, HEADS)
        assert all("segment" in w for w in want)
        _same(stream_rest(client, "segments", demo, HEADS, f"seg-rest-{i}"), want)
        _same(stream_websocket(server.url, "segments", demo, HEADS), want)
        _same(stream_v2_http(server.url, "segments", demo, None, HEADS, f"seg-v2-{i}"), want)
        _same(stream_grpc(f"127.0.0.1:{grpc}", "segments", demo, None, HEADS, 8100 + i), want)


def test_a_batch_answers_each_sequence_as_its_own_predict(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    demos = [stream.sequence for stream in setup["streams"]]
    bodies = [{"keyframes": keyframes_of(demo)} for demo in demos]
    alone = [client.post("/v1/models/segments/predict", json=b).json()["segment"] for b in bodies]
    reply = client.post("/v1/models/segments/predict/batch", json={"instances": bodies})
    assert reply.status_code == 200, reply.text
    assert [r["segment"] for r in reply.json()["results"]] == alone
    assert alone[0] != alone[1]  # the streams end in different segments: the rows are each's


def test_the_segments_are_the_decoders_fold_and_what_training_scores(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    trained = setup["trained"]
    decoder = SegmentDecoder(trained.spec.segments, len(CLASSES))
    changes = {"answer": 0, "argmax": 0}
    for i, stream in enumerate(setup["streams"]):
        served = stream_rest(client, "segments", stream.sequence, HEADS, f"seg-fold-{i}")
        recognition = np.stack([a["recognition"] for a in served])
        state, columns = decoder.initial_state(), []
        featurizer = chain_featurizer(trained.spec)
        states = featurizer.sequence_states(stream.sequence.keyframes)
        for row, restart in zip(recognition, featurizer.restarted(states), strict=True):
            state = decoder.step(state, row, True, bool(restart))
            columns.append(list(decoder.columns(state)))
        assert [list(a["segment"]) for a in served] == columns
        # training scores the same decoding of the forests' own probabilities
        proba = trained.forests.predict_proba(featurizer.features_many(states))
        fresh, restarts = featurizer.fresh(states), featurizer.restarted(states)
        scored = step_classes(trained.spec, proba, fresh, restarts)["recognition"]
        assert list(scored) == [c[0] for c in columns]
        for t, c in enumerate(columns):
            ended = c[2:]
            assert c[1] <= t and (ended == [-1, -1, -1] or ended[2] == c[1] - 1)
        changes["answer"] += int(np.sum(np.diff([c[0] for c in columns]) != 0))
        changes["argmax"] += int(np.sum(np.diff(recognition.argmax(axis=1)) != 0))
    assert changes["answer"] < changes["argmax"], changes  # steadier than each keyframe's


def test_each_keyframe_sent_twice_gives_the_segments_of_once(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    """A client that sends every keyframe twice brings the decoder no new evidence the
    second time: the same actions change at the same keyframes (indices doubled)."""
    stream = setup["streams"][0].sequence
    twice = Sequence(keyframes=[k for k in stream.keyframes for _ in range(2)])
    once = [list(a["segment"]) for a in stream_rest(client, "segments", stream, HEADS, "seg-1x")]
    doubled = [list(a["segment"]) for a in stream_rest(client, "segments", twice, HEADS, "seg-2x")]
    assert [a[0] for a in doubled[1::2]] == [a[0] for a in once] == [a[0] for a in doubled[::2]]
    assert [a[1] for a in doubled[1::2]] == [2 * a[1] for a in once]
    assert len({a[0] for a in once}) > 1  # the stream holds boundaries to place
    assert [list(a["segment"]) for a in predict_prefixes(client, "segments", twice, HEADS)] == (
        doubled
    )


def test_a_token_resumes_the_segment_where_it_was(
    setup: dict[str, Any], client: httpx.Client
) -> None:
    demo: Sequence = setup["streams"][0].sequence
    frames = keyframes_of(demo)
    whole = stream_rest(client, "segments", demo, HEADS, "seg-whole")
    half = len(frames) // 2
    token = None
    for t, frame in enumerate(frames[:half]):
        body = {"keyframes": [frame], "start": t == 0}
        token = client.post("/v1/models/segments/sequences/seg-half", json=body).json()["state"]
    for t, frame in enumerate(frames[half:], start=half):
        body = {"keyframes": [frame], "start": t == half, "state": token if t == half else None}
        reply = client.post("/v1/models/segments/sequences/seg-half", json=body)
        assert reply.status_code == 200, reply.text
        segment = reply.json()["segment"]
        assert [CLASSES.index(segment["action"]), segment["since"]] == list(whole[t]["segment"][:2])
        assert reply.json()["recognition"]["label"] == segment["action"]  # the decoded answer


def test_four_versions_run_live_sequences_side_by_side_in_the_default_budget(
    setup: dict[str, Any], server: Server, client: httpx.Client
) -> None:
    frame = keyframes_of(setup["streams"][0].sequence)[0]
    for version in (1, 2, 3, 4):  # a live sequence pins its version: none may be let go
        reply = client.post(
            f"/v1/models/segments/sequences/pinned-{version}?version={version}",
            json={"keyframes": [frame], "start": True},
        )
        assert reply.status_code == 200, (version, reply.text)
        assert reply.json()["version"] == version
    loads = [
        line["footprint_mb"]
        for line in server.lines
        if str(line.get("message", "")).startswith("loaded segments:")
    ]
    print(f"footprints of the four versions: {loads} MB (model.onnx: "
          f"{setup['manifests'][0].files['model.onnx'].size / MB:.1f} MB)")  # fmt: skip
    assert len(loads) == 4 and sum(loads) <= 384


def test_gnet_evaluate_reports_the_segments_offline_and_over_the_api(
    setup: dict[str, Any], server: Server, client: httpx.Client, tmp_path: Path
) -> None:
    data = tmp_path / "demos"
    data.mkdir()
    picked = [d for d in setup["test"] if d.name in setup["picked"]]  # the first stream's
    assert len(picked) == 3
    for demo in picked:
        body = demo.sequence.model_dump(mode="json")
        body["source"] = {"dataset": "maniac", "demo": demo.name, "action": demo.label}
        (data / f"{demo.name}.json").write_text(json.dumps(body))
    reports = {}
    for way, where in (
        ("offline", ["--store", str(setup["store"].root)]),
        ("url", ["--url", server.url]),
    ):
        out = tmp_path / way
        assert (
            main(
                ["evaluate", "--model", "segments", "--data", str(data), *where, "--out", str(out)]
            )
            == 0
        )
        reports[way] = json.loads((out / "answers.json").read_text())
    assert reports["offline"] == reports["url"]  # the same decoded answers both ways
    for demo in picked:
        listed = reports["offline"][demo.name]
        segments = listed["segments"]
        keyframes = len(demo.sequence.keyframes)
        assert segments[0]["start"] == 0 and segments[-1]["end"] == keyframes - 1
        for before, after in itertools.pairwise(segments):
            assert after["start"] == before["end"] + 1
        assert listed["recognition"][-1] == segments[-1]["action"]
        served = stream_rest(client, "segments", demo.sequence, HEADS, f"seg-eval-{demo.name}")
        assert listed["recognition"] == [CLASSES[int(a["segment"][0])] for a in served]
