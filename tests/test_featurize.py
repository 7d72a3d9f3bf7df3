"""Featurization of hand-made scene graphs: features, edges, errors, windows, batching."""

import numpy as np
import pytest

from scene_graph import (
    Edge,
    FeaturizationError,
    GraphArrays,
    InputSpec,
    Keyframe,
    Node,
    Sequence,
    batch_graphs,
    featurize_last_window,
    featurize_window,
    sliding_windows,
)

LABELS = ["Hand", "Knife", "Cucumber"]
HAND, KNIFE, CUCUMBER = 0, 1, 2
TOUCHING = 0
NEXT, PREV = 1, 2  # R = len(relations) = 1


@pytest.fixture
def spec() -> InputSpec:
    return InputSpec(
        object_labels=LABELS,
        relations=["touching"],
        null_relations=["no_connection"],
        window=3,
    )


def _kf(nodes, edges=()) -> Keyframe:
    return Keyframe(
        nodes=[Node(id=i, label=label) for i, label in nodes],
        edges=[Edge(source=s, target=t, relation=r) for s, t, r in edges],
    )


@pytest.fixture
def keyframes() -> list[Keyframe]:
    """Track 1 (Hand) and 2 (Knife) in all three keyframes; 3 (Cucumber) skips keyframe 1.

    Node rows: kf0 -> 0 (1), 1 (2), 2 (3); kf1 -> 3 (1), 4 (2); kf2 -> 5 (1), 6 (2), 7 (3).
    """
    return [
        _kf(
            [(1, "Hand"), (2, "Knife"), (3, "Cucumber")],
            [(1, 2, "touching"), (2, 3, "no_connection")],
        ),
        _kf([(1, "Hand"), (2, "Knife")], [(2, 1, "touching")]),
        _kf(
            [(1, "Hand"), (2, "Knife"), (3, "Cucumber")],
            [(1, 2, "touching"), (3, 1, "touching"), (2, 3, "no_connection")],
        ),
    ]


def _triples(graph: GraphArrays) -> list[tuple[int, int, int]]:
    return [
        (int(s), int(t), int(r))
        for s, t, r in zip(graph.edge_index[0], graph.edge_index[1], graph.edge_type, strict=True)
    ]


EXPECTED_SPATIAL = {
    (0, 1, TOUCHING),
    (1, 0, TOUCHING),  # kf0: 1-2
    (4, 3, TOUCHING),
    (3, 4, TOUCHING),  # kf1: 2-1
    (5, 6, TOUCHING),
    (6, 5, TOUCHING),  # kf2: 1-2
    (7, 5, TOUCHING),
    (5, 7, TOUCHING),  # kf2: 3-1
}
EXPECTED_TEMPORAL = {
    (0, 3, NEXT),
    (3, 0, PREV),
    (3, 5, NEXT),
    (5, 3, PREV),  # track 1
    (1, 4, NEXT),
    (4, 1, PREV),
    (4, 6, NEXT),
    (6, 4, PREV),  # track 2
}


def test_one_hot_features_in_keyframe_then_node_order(spec, keyframes):
    graph = featurize_window(keyframes, spec)
    expected_classes = [HAND, KNIFE, CUCUMBER, HAND, KNIFE, HAND, KNIFE, CUCUMBER]
    expected = np.eye(len(LABELS), dtype=np.float32)[expected_classes]
    np.testing.assert_array_equal(graph.x, expected)
    assert graph.num_nodes == 8
    assert graph.graph_sizes.tolist() == [8]


def test_track_seen_in_three_keyframes_is_three_nodes(spec, keyframes):
    graph = featurize_window(keyframes, spec)
    hand_rows = np.flatnonzero(graph.x[:, HAND] == 1.0).tolist()
    assert hand_rows == [0, 3, 5]
    assert np.flatnonzero(graph.x[:, CUCUMBER] == 1.0).tolist() == [2, 7]


def test_node_order_follows_listing_not_track_id(spec):
    graph = featurize_window([_kf([(9, "Cucumber"), (1, "Hand"), (5, "Knife")])], spec)
    assert graph.x.argmax(axis=1).tolist() == [CUCUMBER, HAND, KNIFE]


def test_exact_edge_triples(spec, keyframes):
    graph = featurize_window(keyframes, spec)
    triples = _triples(graph)
    assert len(triples) == len(set(triples)), "duplicate edges"
    assert set(triples) == EXPECTED_SPATIAL | EXPECTED_TEMPORAL


def test_spatial_edges_in_both_directions_with_relation_type(spec):
    graph = featurize_window([_kf([(1, "Hand"), (2, "Knife")], [(1, 2, "touching")])], spec)
    assert sorted(_triples(graph)) == [(0, 1, TOUCHING), (1, 0, TOUCHING)]


def test_edge_listed_both_ways_is_not_duplicated(spec):
    graph = featurize_window(
        [_kf([(1, "Hand"), (2, "Knife")], [(1, 2, "touching"), (2, 1, "touching")])], spec
    )
    assert sorted(_triples(graph)) == [(0, 1, TOUCHING), (1, 0, TOUCHING)]


def test_null_relation_gives_no_edge(spec):
    graph = featurize_window([_kf([(1, "Hand"), (2, "Knife")], [(1, 2, "no_connection")])], spec)
    assert graph.num_edges == 0
    assert graph.edge_index.shape == (2, 0)
    assert graph.edge_type.shape == (0,)


def test_no_temporal_edge_for_a_track_that_skips_a_keyframe(spec, keyframes):
    graph = featurize_window(keyframes, spec)
    pairs = {(s, t) for s, t, _ in _triples(graph)}
    assert (2, 7) not in pairs
    assert (7, 2) not in pairs
    # The cucumber copies (rows 2 and 7) take part in no temporal edge at all.
    temporal = [(s, t) for s, t, r in _triples(graph) if r in (NEXT, PREV)]
    assert all(2 not in pair and 7 not in pair for pair in temporal)


def test_temporal_edges_only_between_consecutive_keyframes(spec):
    # The same track in all three keyframes: rows 0, 1, 2; no 0 <-> 2 edge.
    graph = featurize_window([_kf([(4, "Hand")]) for _ in range(3)], spec)
    assert sorted(_triples(graph)) == [(0, 1, NEXT), (1, 0, PREV), (1, 2, NEXT), (2, 1, PREV)]


def test_temporal_edges_off(keyframes):
    spec = InputSpec(
        object_labels=LABELS,
        relations=["touching"],
        null_relations=["no_connection"],
        window=3,
        temporal_edges=False,
    )
    graph = featurize_window(keyframes, spec)
    assert set(_triples(graph)) == EXPECTED_SPATIAL
    assert spec.num_edge_types == 1


def test_temporal_type_ids_follow_the_relations():
    spec = InputSpec(object_labels=LABELS, relations=["touching", "on_top"], window=2)
    graph = featurize_window(
        [_kf([(1, "Hand"), (2, "Knife")], [(1, 2, "on_top")]), _kf([(1, "Hand")])], spec
    )
    assert sorted(_triples(graph)) == [(0, 1, 1), (0, 2, 2), (1, 0, 1), (2, 0, 3)]
    assert spec.edge_type_names == ["touching", "on_top", "temporal_next", "temporal_prev"]


def test_unknown_label_names_field_and_vocabulary(spec):
    with pytest.raises(FeaturizationError) as caught:
        featurize_window([_kf([(1, "Hand")]), _kf([(1, "Spoon"), (2, "Hand")])], spec)
    error = caught.value
    assert error.field == "keyframes[1].nodes[0].label"
    assert error.allowed == LABELS
    assert "Spoon" in str(error)
    assert isinstance(error, ValueError)


def test_unknown_label_field_counts_from_first_index(spec):
    with pytest.raises(FeaturizationError) as caught:
        featurize_window([_kf([(1, "Hand"), (2, "Bowl")])], spec, first_index=5)
    assert caught.value.field == "keyframes[5].nodes[1].label"


def test_unknown_relation_names_field_and_vocabulary(spec):
    frames = [
        _kf([(1, "Hand"), (2, "Knife")]),
        _kf([(1, "Hand"), (2, "Knife")], [(1, 2, "touching"), (2, 1, "holding")]),
    ]
    with pytest.raises(FeaturizationError) as caught:
        featurize_window(frames, spec)
    error = caught.value
    assert error.field == "keyframes[1].edges[1].relation"
    assert error.allowed == ["touching", "no_connection"]
    assert "holding" in str(error)


def test_more_keyframes_than_window_raises(spec):
    with pytest.raises(FeaturizationError, match="window of 3") as caught:
        featurize_window([_kf([(1, "Hand")]) for _ in range(4)], spec)
    assert caught.value.field == "keyframes"


def test_no_keyframes_raises(spec):
    with pytest.raises(FeaturizationError) as caught:
        featurize_window([], spec)
    assert caught.value.field == "keyframes"


def test_all_empty_window_raises(spec):
    with pytest.raises(FeaturizationError, match="no nodes") as caught:
        featurize_window([Keyframe(), Keyframe()], spec)
    assert caught.value.field == "keyframes"


def test_window_with_one_empty_keyframe_is_fine(spec):
    graph = featurize_window([_kf([(1, "Hand")]), Keyframe(), _kf([(1, "Hand")])], spec)
    assert graph.num_nodes == 2
    assert graph.num_edges == 0  # the empty keyframe breaks the track


def test_dtypes_and_shapes(spec, keyframes):
    graph = featurize_window(keyframes, spec)
    assert graph.x.dtype == np.float32
    assert graph.edge_index.dtype == np.int64
    assert graph.edge_type.dtype == np.int64
    assert graph.graph_sizes.dtype == np.int64
    num_edges = len(EXPECTED_SPATIAL | EXPECTED_TEMPORAL)
    assert graph.x.shape == (8, len(LABELS))
    assert graph.edge_index.shape == (2, num_edges)
    assert graph.edge_type.shape == (num_edges,)
    assert graph.graph_sizes.shape == (1,)
    assert graph.num_edges == num_edges
    assert graph.num_graphs == 1
    assert graph.edge_index.flags["C_CONTIGUOUS"]
    assert graph.edge_type.flags["C_CONTIGUOUS"]


def test_dtypes_when_there_are_no_edges(spec):
    graph = featurize_window([_kf([(1, "Hand")])], spec)
    assert graph.edge_index.dtype == np.int64
    assert graph.edge_type.dtype == np.int64
    assert graph.edge_index.shape == (2, 0)


def _assert_byte_identical(a: GraphArrays, b: GraphArrays) -> None:
    for name in ("x", "edge_index", "edge_type", "graph_sizes"):
        left, right = getattr(a, name), getattr(b, name)
        assert left.dtype == right.dtype, name
        assert left.shape == right.shape, name
        assert left.tobytes() == right.tobytes(), name


def test_edges_listed_the_other_way_round_give_identical_arrays(spec):
    nodes = [(1, "Hand"), (2, "Knife"), (3, "Cucumber")]
    forward = [_kf(nodes, [(1, 2, "touching"), (2, 3, "touching"), (1, 3, "no_connection")])]
    backward = [_kf(nodes, [(3, 1, "no_connection"), (3, 2, "touching"), (2, 1, "touching")])]
    _assert_byte_identical(featurize_window(forward, spec), featurize_window(backward, spec))


def test_reversed_edge_lists_of_a_whole_window_give_identical_arrays(spec, keyframes):
    reversed_frames = [
        Keyframe(
            nodes=kf.nodes,
            edges=[
                Edge(source=e.target, target=e.source, relation=e.relation)
                for e in reversed(kf.edges)
            ],
        )
        for kf in keyframes
    ]
    _assert_byte_identical(
        featurize_window(keyframes, spec), featurize_window(reversed_frames, spec)
    )


def test_batch_graphs_shifts_edges_and_concatenates_sizes(spec, keyframes):
    first = featurize_window([_kf([(1, "Hand"), (2, "Knife")], [(1, 2, "touching")])], spec)
    second = featurize_window(keyframes, spec)
    third = featurize_window([_kf([(5, "Cucumber"), (6, "Knife")], [(6, 5, "touching")])], spec)
    batch = batch_graphs([first, second, third])
    assert batch.graph_sizes.tolist() == [2, 8, 2]
    assert batch.graph_sizes.dtype == np.int64
    assert batch.num_graphs == 3
    assert batch.num_nodes == 12
    np.testing.assert_array_equal(batch.x, np.concatenate([first.x, second.x, third.x]))
    expected_index = np.concatenate(
        [first.edge_index, second.edge_index + 2, third.edge_index + 10], axis=1
    )
    np.testing.assert_array_equal(batch.edge_index, expected_index)
    np.testing.assert_array_equal(
        batch.edge_type, np.concatenate([first.edge_type, second.edge_type, third.edge_type])
    )
    assert sorted(_triples(batch)[-2:]) == [(10, 11, TOUCHING), (11, 10, TOUCHING)]
    assert batch.edge_index.dtype == np.int64
    assert batch.edge_type.dtype == np.int64


def test_batch_of_one_is_the_graph(spec, keyframes):
    graph = featurize_window(keyframes, spec)
    _assert_byte_identical(batch_graphs([graph]), graph)


def test_batch_of_none_raises():
    with pytest.raises(ValueError):
        batch_graphs([])


def test_sliding_windows():
    assert list(sliding_windows(6, 4)) == [(0, 4), (1, 5), (2, 6)]
    assert list(sliding_windows(3, 4)) == [(0, 3)]
    assert list(sliding_windows(4, 4)) == [(0, 4)]
    assert list(sliding_windows(5, 1)) == [(i, i + 1) for i in range(5)]


def _sequence_of(count: int) -> list[Keyframe]:
    """Keyframe k holds k + 1 Hand nodes (ids 0..k), so a window's node count tells it apart."""
    return [_kf([(i, "Hand") for i in range(k + 1)]) for k in range(count)]


def test_featurize_last_window_uses_last_w_keyframes(spec):
    frames = _sequence_of(6)
    graph = featurize_last_window(Sequence(keyframes=frames), spec)
    assert graph.num_nodes == 4 + 5 + 6
    _assert_byte_identical(graph, featurize_window(frames[3:], spec))


def test_featurize_last_window_of_a_short_sequence_takes_all(spec):
    frames = _sequence_of(2)
    graph = featurize_last_window(Sequence(keyframes=frames), spec)
    _assert_byte_identical(graph, featurize_window(frames, spec))


def test_featurize_last_window_ignores_keyframes_before_the_window(spec):
    frames = [_kf([(1, "Spoon")]), *_sequence_of(3)]
    graph = featurize_last_window(Sequence(keyframes=frames), spec)
    assert graph.num_nodes == 1 + 2 + 3


def test_featurize_last_window_errors_index_the_full_sequence(spec):
    frames = [*_sequence_of(4), _kf([(1, "Hand"), (2, "Bowl")]), _kf([(1, "Hand")])]
    with pytest.raises(FeaturizationError) as caught:
        featurize_last_window(Sequence(keyframes=frames), spec)
    assert caught.value.field == "keyframes[4].nodes[1].label"
    frames = [*_sequence_of(5), _kf([(1, "Hand"), (2, "Knife")], [(1, 2, "pushing")])]
    with pytest.raises(FeaturizationError) as caught:
        featurize_last_window(Sequence(keyframes=frames), spec)
    assert caught.value.field == "keyframes[5].edges[0].relation"


STARTED, ENDED = 3, 4  # after touching (0) and the two temporal types


def test_relation_change_edges_mark_onsets_and_offsets() -> None:
    spec = InputSpec(object_labels=LABELS, relations=["touching"], window=3, relation_changes=True)
    assert spec.edge_type_names == [
        "touching",
        "temporal_next",
        "temporal_prev",
        "touching_started",
        "touching_ended",
    ]
    frames = [
        _kf([(1, "Hand"), (2, "Knife"), (3, "Cucumber")], [(1, 2, "touching")]),
        # 1-2 ends, 2-3 starts
        _kf([(1, "Hand"), (2, "Knife"), (3, "Cucumber")], [(3, 2, "touching")]),
        # 2-3 holds; track 1 leaves, so nothing can be said about 1-x
        _kf([(2, "Knife"), (3, "Cucumber")], [(2, 3, "touching")]),
    ]
    graph = featurize_window(frames, spec)
    changes = {t for t in _triples(graph) if t[2] >= STARTED}
    # Rows: kf0 -> 0,1,2; kf1 -> 3,4,5; kf2 -> 6,7.
    assert changes == {(4, 5, STARTED), (5, 4, STARTED), (3, 4, ENDED), (4, 3, ENDED)}


def test_relation_changes_off_by_default(spec, keyframes) -> None:
    graph = featurize_window(keyframes, spec)
    assert int(graph.edge_type.max()) <= PREV


def test_position_features_count_slots_from_the_newest_keyframe() -> None:
    spec = InputSpec(object_labels=LABELS, relations=["touching"], window=3, position_features=True)
    assert spec.num_node_features == len(LABELS) + 3
    frames = [_kf([(1, "Hand")]), _kf([(1, "Hand"), (2, "Knife")])]  # two of three slots
    graph = featurize_window(frames, spec)
    slots = graph.x[:, len(LABELS) :].argmax(axis=1)
    assert slots.tolist() == [1, 2, 2]
    assert graph.x[:, : len(LABELS)].argmax(axis=1).tolist() == [HAND, HAND, KNIFE]
