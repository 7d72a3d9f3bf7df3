"""A large sequence body read a keyframe at a time (``service/dataplane/piecewise.py``)
answers exactly what the whole-body parse answers, or leaves the body to it."""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, TypeAdapter, ValidationError

from scene_graph import Sequence
from service import bodies
from service.bodies import OFF_LOOP_BYTES, parse_body, parse_large_body
from service.dataplane import piecewise
from service.dataplane.piecewise import batch_in_pieces, keyframe_spans, sequence_in_pieces
from service.schemas import BatchRequest
from training.data.maniac import load_maniac

WHOLE: TypeAdapter[Sequence] = TypeAdapter(Sequence)
WHOLE_BATCH: TypeAdapter[BatchRequest] = TypeAdapter(BatchRequest)


def whole(raw: bytes) -> Sequence | None:
    try:
        return WHOLE.validate_json(raw)
    except ValidationError:
        return None


def test_every_maniac_demo_reads_as_the_whole_parse(data_root: Path) -> None:
    demos = [d.sequence for split in load_maniac(data_root).values() for d in split]
    assert len(demos) == 120
    for demo in demos:
        for raw in (
            demo.model_dump_json().encode(),
            json.dumps(demo.model_dump(), indent=2).encode(),
        ):
            assert sequence_in_pieces(raw) == WHOLE.validate_json(raw)


def test_batches_of_maniac_demos_read_as_the_whole_parse(data_root: Path) -> None:
    demos = [d.sequence.model_dump() for d in load_maniac(data_root)["test"]]
    for size in (1, 3, 8):
        raw = json.dumps({"instances": demos[:size]}).encode()
        found = batch_in_pieces(raw)
        assert found is not None and found == WHOLE_BATCH.validate_json(raw)
        assert [len(s.keyframes) for s in found.instances] == [
            len(d["keyframes"]) for d in demos[:size]
        ]


def heavy(keyframes: int = 16, nodes: int = 33, edges: int = 1024) -> dict[str, Any]:
    """The noisy neighbour's heaviest admitted ``/predict``: ~1 MB."""
    ids = range(nodes)
    frame = {
        "nodes": [{"id": i, "label": "hand", "position": [0.1 * i, 0.2, 0.0]} for i in ids],
        "edges": [
            {"source": e % nodes, "target": (e + 1 + e // nodes) % nodes, "relation": "touching"}
            for e in range(edges)
        ],
    }
    copies = [json.loads(json.dumps(frame)) for _ in range(keyframes)]
    return {"keyframes": copies, "source": {"dataset": "maniac", "demo": "x"}}


def test_the_heaviest_body_reads_as_the_whole_parse() -> None:
    body = heavy()
    for frame in body["keyframes"]:  # no self-loops: a valid body
        frame["edges"] = [e for e in frame["edges"] if e["source"] != e["target"]]
    raw = json.dumps(body).encode()
    assert len(raw) > OFF_LOOP_BYTES
    spans = keyframe_spans(raw)
    assert spans is not None and len(spans) == 16
    assert all(raw[a:b].startswith(b'{"nodes"') and raw[b - 1 : b] == b"}" for a, b in spans)
    found = sequence_in_pieces(raw)
    assert found is not None and found == WHOLE.validate_json(raw)


SMALL = {"nodes": [{"id": 1, "label": "hand"}, {"id": 2, "label": "knife"}], "edges": []}


@pytest.mark.parametrize(
    "body",
    [
        {"keyframes": [SMALL, SMALL]},
        {"keyframes": [{"nodes": [{"id": 1, "label": "a{b]"}]}]},
        {"keyframes": [SMALL], "source": {"dataset": "d", "demo": "x", "keyframe_ids": [7]}},
        {
            "keyframes": [SMALL, SMALL, SMALL],
            "source": {
                "dataset": "d",
                "demo": "x",
                "segments": [
                    {"start": 0, "end": 2, "action": "cutting"},
                    {"start": 2, "end": 3, "action": "chopping"},
                ],
            },
        },
        {"keyframes": [{"nodes": [{"id": 1.0, "label": "hand", "position": [1, 2, 3]}]}]},
        {"keyframes": [{}, {"edges": []}]},
    ],
)
def test_a_plain_body_is_read_in_pieces_as_the_whole_parse_reads_it(body: Any) -> None:
    raw = json.dumps(body).encode()
    found = sequence_in_pieces(raw)
    assert found is not None and found == WHOLE.validate_json(raw)


@pytest.mark.parametrize(
    "body",
    [
        # refused by the whole parse, or read in its own way
        {"keyframes": [SMALL], "source": {"dataset": "d", "demo": "x", "keyframe_ids": [1, 2]}},
        {"keyframes": [SMALL], "extra": {"a": [{"b": 1}]}},
        {"keyframes": [SMALL], "source": {"dataset": "d", "demo": "x", "note": {"k": 1}}},
        {"keyframes": [[SMALL]]},
        {"keyframes": [SMALL, 3]},
        {"keyframes": []},
        {"keyframes": [{"nodes": [{"id": 1, "label": "x"}, {"id": 1, "label": "y"}]}]},
        {"keyframes": [{"nodes": [{"id": 1, "label": "h\u00e9"}]}]},
        [SMALL],
    ],
)
def test_any_other_body_is_left_to_the_whole_parse(body: Any) -> None:
    raw = json.dumps(body).encode()
    found = sequence_in_pieces(raw)
    expected = whole(raw)
    assert found is None or found == expected
    if expected is None:
        assert found is None  # never accepts what the whole parse refuses


@pytest.mark.parametrize(
    "raw",
    [
        b'{"keyframes": [{"nodes": [{"id": 1, "label": "a\\"b"}]}]}',  # an escaped quote
        b'{"keyframes": [{"nodes": [{"id": 1, "label": "hand", "position": [NaN, 0, 0]}]}]}',
        b'{"keyframes": [{}], "keyframes": [{}, {}]}',  # a repeated member
        b'{"keyframes": [{}]} trailing',
        b'{"keyframes": [{"nodes": [}]}',
        b"",
    ],
)
def test_what_the_parsers_may_read_differently_is_left_to_the_whole_parse(raw: bytes) -> None:
    found = sequence_in_pieces(raw)
    assert found is None or found == whole(raw)


def test_a_large_body_goes_through_the_pieces_and_answers_as_before(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    body = heavy(keyframes=3, edges=600)
    for frame in body["keyframes"]:
        frame["edges"] = [e for e in frame["edges"] if e["source"] != e["target"]]
    raw = json.dumps(body).encode()
    assert len(raw) > OFF_LOOP_BYTES
    calls: list[int] = []
    read = piecewise.sequence_in_pieces

    def counted(data: bytes, between: piecewise.Between | None) -> Sequence | None:
        calls.append(len(data))
        return read(data, between)

    table: dict[type[BaseModel], Callable[[bytes, piecewise.Between | None], BaseModel | None]]
    table = bodies._IN_PIECES
    key: type[BaseModel] = Sequence
    monkeypatch.setitem(table, key, counted)
    assert parse_large_body(raw, "application/json", Sequence) == parse_body(
        raw, "application/json", Sequence
    )
    assert calls == [len(raw)]
    # A bad keyframe deep in a large body: the whole parse's own error, field path and all.
    body["keyframes"][2]["edges"][5]["target"] = 999
    bad = json.dumps(body).encode()
    with pytest.raises(RequestValidationError) as piecewise_error:
        parse_large_body(bad, "application/json", Sequence)
    with pytest.raises(RequestValidationError) as whole_error:
        parse_body(bad, "application/json", Sequence)
    said = [
        [(e["type"], e["loc"], e["msg"]) for e in caught.value.errors()]
        for caught in (piecewise_error, whole_error)
    ]
    assert said[0] == said[1]
    assert said[0][0][1][:3] == ("body", "keyframes", 2)


def test_a_large_batch_answers_as_the_whole_parse_and_its_errors_too() -> None:
    body = heavy(keyframes=3, edges=300)
    for frame in body["keyframes"]:
        frame["edges"] = [e for e in frame["edges"] if e["source"] != e["target"]]
    short = {"keyframes": body["keyframes"][:1]}
    batch = {"instances": [body, short, json.loads(json.dumps(body))]}
    raw = json.dumps(batch).encode()
    assert len(raw) > OFF_LOOP_BYTES
    found = batch_in_pieces(raw)
    assert found is not None and found == WHOLE_BATCH.validate_json(raw)
    assert parse_large_body(raw, None, BatchRequest) == found
    batch["instances"][2]["keyframes"][1]["nodes"][0]["label"] = ""
    bad = json.dumps(batch).encode()
    assert batch_in_pieces(bad) is None
    with pytest.raises(RequestValidationError) as caught:
        parse_large_body(bad, None, BatchRequest)
    assert caught.value.errors()[0]["loc"][:5] == ("body", "instances", 2, "keyframes", 1)


# -- courtesy: the interpreter left to the requests beside a large parse ----------------


def test_between_is_called_between_every_two_keyframes_and_the_answer_is_the_same() -> None:
    raw = json.dumps(heavy(keyframes=5, edges=200)).encode()
    spent: list[float] = []
    found = sequence_in_pieces(raw, spent.append)
    assert found is not None and found == WHOLE.validate_json(raw)
    assert len(spent) == 4 and all(s > 0 for s in spent)
    batch = {"instances": [heavy(keyframes=2, edges=50), heavy(keyframes=3, edges=50)]}
    spent.clear()
    assert batch_in_pieces(json.dumps(batch).encode(), spent.append) is not None
    assert len(spent) == 4


def test_courtesy_sleeps_twice_the_keyframes_time_capped_only_while_others_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    slept: list[float] = []
    monkeypatch.setattr(piecewise.time, "sleep", slept.append)
    others = [True]
    courtesy = piecewise.Courtesy(lambda: others[0])
    courtesy(0.001)
    courtesy(0.02)
    others[0] = False
    courtesy(0.001)
    assert slept == [pytest.approx(0.002), 0.005]


def test_a_large_body_is_courteous_while_another_request_is_in_progress(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``counted_then_parsed`` hands the large parse a courtesy that reads the admission's
    requests in progress: this one alone (1) is not courteous, one more (2) is."""
    from service.assembly import Service
    from service.settings import Settings

    service = Service(Settings(store=tmp_path))
    given: list[piecewise.Between | None] = []

    def parse(raw: bytes, kind: str | None, model: type[BaseModel], between: Any) -> Any:
        given.append(between)
        return parse_body(raw, kind, model)

    monkeypatch.setattr(bodies, "parse_large_body", parse)
    raw = json.dumps(heavy(keyframes=4, edges=400)).encode()
    assert len(raw) >= OFF_LOOP_BYTES
    parsed = asyncio.run(bodies.counted_then_parsed(service, raw, None, Sequence, None))
    assert parsed == WHOLE.validate_json(raw)
    (courtesy,) = given
    assert isinstance(courtesy, piecewise.Courtesy)
    service.admission.inflight = 1
    assert not courtesy.others()
    service.admission.inflight = 2
    assert courtesy.others()
