"""The pydantic scene-graph schema: what a keyframe and a sequence accept and reject."""

import json
from typing import Any

import pytest
from pydantic import TypeAdapter, ValidationError

from scene_graph import Edge, Keyframe, Node, Sequence


def _keyframe() -> Keyframe:
    return Keyframe(
        nodes=[Node(id=0, label="Hand"), Node(id=7, label="Knife"), Node(id=3, label="Cucumber")],
        edges=[
            Edge(source=0, target=7, relation="touching"),
            Edge(source=7, target=3, relation="no_connection"),
        ],
    )


def test_keyframe_round_trips_through_json():
    keyframe = _keyframe()
    again = Keyframe.model_validate_json(keyframe.model_dump_json())
    assert again == keyframe
    assert [node.id for node in again.nodes] == [0, 7, 3]
    assert again.edges[1].relation == "no_connection"


def test_sequence_round_trips_through_json():
    sequence = Sequence(keyframes=[_keyframe(), Keyframe(nodes=[Node(id=1, label="Bowl")])])
    again = Sequence.model_validate_json(sequence.model_dump_json())
    assert again == sequence
    assert len(again.keyframes) == 2
    assert again.keyframes[1].edges == []


def test_keyframe_from_plain_json_text():
    text = (
        '{"nodes": [{"id": 1, "label": "Hand"}, {"id": 2, "label": "Knife"}],'
        ' "edges": [{"source": 1, "target": 2, "relation": "touching"}]}'
    )
    keyframe = Keyframe.model_validate_json(text)
    assert keyframe.nodes[1] == Node(id=2, label="Knife")
    assert keyframe.edges == [Edge(source=1, target=2, relation="touching")]


def test_duplicate_node_id_is_rejected_naming_it():
    with pytest.raises(ValidationError, match="duplicate node id 42"):
        Keyframe(nodes=[Node(id=42, label="Hand"), Node(id=42, label="Knife")])


def test_edge_to_missing_node_is_rejected_naming_edge_index_and_id():
    with pytest.raises(ValidationError) as caught:
        Keyframe(
            nodes=[Node(id=1, label="Hand"), Node(id=2, label="Knife")],
            edges=[
                Edge(source=1, target=2, relation="touching"),
                Edge(source=2, target=9, relation="touching"),
            ],
        )
    message = str(caught.value)
    assert "edges[1].target" in message
    assert "9" in message
    assert "names no node" in message


def test_edge_from_missing_node_is_rejected_naming_source():
    with pytest.raises(ValidationError, match=r"edges\[0\]\.source = 5"):
        Keyframe(
            nodes=[Node(id=1, label="Hand")],
            edges=[Edge(source=5, target=1, relation="touching")],
        )


def test_self_loop_is_rejected():
    with pytest.raises(ValidationError, match=r"edges\[0\] is a self-loop on node 1"):
        Keyframe(
            nodes=[Node(id=1, label="Hand"), Node(id=2, label="Knife")],
            edges=[Edge(source=1, target=1, relation="touching")],
        )


def test_empty_keyframe_list_is_rejected():
    with pytest.raises(ValidationError, match="keyframes"):
        Sequence(keyframes=[])
    with pytest.raises(ValidationError):
        Sequence.model_validate_json('{"keyframes": []}')


def test_missing_keyframes_field_is_rejected():
    with pytest.raises(ValidationError):
        Sequence.model_validate({})


# Nodes and edges are slotted dataclasses, whose extras pydantic words as keyword
# arguments; models word theirs as extra inputs. The service words both alike
# (test_service_words_an_extra_field_of_a_node_as_a_models).
KEYWORD, EXTRA = r"(colour|weight|pos_X)\s+Unexpected keyword argument", r"Extra inputs"


@pytest.mark.parametrize(
    ("model", "data", "words"),
    [
        (Node, {"id": 1, "label": "Hand", "colour": "red"}, KEYWORD),
        (Edge, {"source": 1, "target": 2, "relation": "touching", "weight": 1.0}, KEYWORD),
        (Keyframe, {"nodes": [], "edges": [], "timestamp": 3}, EXTRA),
        (Sequence, {"keyframes": [{"nodes": [{"id": 1, "label": "Hand"}]}], "scene": "x"}, EXTRA),
        (Keyframe, {"nodes": [{"id": 1, "label": "Hand", "pos_X": 0.5}]}, KEYWORD),
    ],
)
def test_extra_fields_are_rejected(model, data, words):
    with pytest.raises(ValidationError, match=words):
        TypeAdapter(model).validate_python(data)


@pytest.mark.parametrize(
    ("model", "data"),
    [
        (Node, {"id": -1, "label": "Hand"}),
        (Edge, {"source": -3, "target": 2, "relation": "touching"}),
        (Edge, {"source": 1, "target": -2, "relation": "touching"}),
    ],
)
def test_negative_ids_are_rejected(model, data):
    with pytest.raises(ValidationError, match="greater than or equal to 0"):
        TypeAdapter(model).validate_python(data)


def test_zero_id_and_empty_keyframe_are_accepted():
    assert Node(id=0, label="Hand").id == 0
    assert Keyframe().nodes == []
    assert Sequence(keyframes=[Keyframe()]).keyframes[0].edges == []


def test_empty_label_is_rejected():
    with pytest.raises(ValidationError):
        Node(id=1, label="")


@pytest.mark.parametrize(
    ("keyframe", "field"),
    [
        ({"nodes": [{"id": 1, "label": "Hand", "pos_X": 0.5}]}, "keyframes[0].nodes[0].pos_X"),
        (
            {
                "nodes": [{"id": 1, "label": "Hand"}, {"id": 2, "label": "Cup"}],
                "edges": [{"source": 1, "target": 2, "relation": "touching", "weight": 1}],
            },
            "keyframes[0].edges[0].weight",
        ),
    ],
)
def test_service_words_an_extra_field_of_a_node_as_a_models(
    keyframe: dict[str, Any], field: str
) -> None:
    """A node's or an edge's unknown field is answered as any other model's (HTTP, and the
    transports that word a document through ``invalid_input_of``), naming the field."""
    from fastapi.exceptions import RequestValidationError

    from service.bodies import parse_body
    from service.errors import http_error_of
    from service.fields import invalid_input_of

    body = json.dumps({"keyframes": [keyframe]}).encode()
    with pytest.raises(RequestValidationError) as refused:
        parse_body(body, "application/json", Sequence)
    answer = http_error_of(refused.value)
    assert answer is not None and answer.status == 422
    assert (answer.message, answer.field) == ("Extra inputs are not permitted", field)
    with pytest.raises(ValidationError) as raw:
        Sequence.model_validate_json(body)
    words = invalid_input_of(raw.value)
    assert (words.message, words.field) == ("Extra inputs are not permitted", field)
