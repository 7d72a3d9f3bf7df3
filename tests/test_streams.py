"""Continuous streams: the seeded cut and carried generator on real MANIAC demos, the
segmentation metrics on answers worked out by hand, and a chain whose state stays bounded
and lets go of what has finished, however long the stream."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from scene_graph import FeaturizationError, Keyframe, Node, Segment
from scene_graph.chain import ChainFeaturizer
from scene_graph.chain_layout import COLUMN
from tests.test_chain_features import _assert_same_reading
from training.data.labelled import LabelledSequence
from training.data.maniac import load_maniac
from training.families.chain import CHAIN_DEFAULT, chain_spec
from training.families.stream import STREAM_OPTIONS
from training.perturb import repeat_every_keyframe, rescaled
from training.streams.chained import chain_demos, demo_spread, make_streams, unit_streams
from training.streams.segmentation import (
    boundary_delays,
    edit_score,
    next_action,
    overlap_counts,
    segments_of,
    stream_figures,
)

HANDS = ("Hand", "Arm", "Body")


@pytest.fixture(scope="module")
def test_demos(data_root: Path) -> list[LabelledSequence]:
    return load_maniac(data_root)["test"]


def _segments(stream: LabelledSequence) -> list[Segment]:
    source = stream.sequence.source
    assert source is not None and source.segments is not None
    return source.segments


def _spread(keyframes: list[Keyframe]) -> float:
    spread = demo_spread(keyframes)
    assert spread is not None
    return spread


def _ids(stream: LabelledSequence, start: int, end: int) -> set[int]:
    return {n.id for k in stream.sequence.keyframes[start:end] for n in k.nodes}


def test_streams_are_seeded_chains_of_different_actions(test_demos: list[LabelledSequence]) -> None:
    a = make_streams(test_demos, "cut", 6, np.random.default_rng(3), HANDS)
    b = make_streams(test_demos, "cut", 6, np.random.default_rng(3), HANDS)
    assert [s.sequence for s in a] == [s.sequence for s in b]
    for stream in a:
        segments = _segments(stream)
        assert 4 <= len(segments) <= 6
        assert len({s.action for s in segments}) == len(segments)
        assert segments[0].start == 0 and segments[-1].end == len(stream.sequence.keyframes)
        assert list(stream.labels) == [s.action for s in segments for _ in range(s.start, s.end)]
        assert len(stream.labels) == sum(s.end - s.start for s in segments)
    other = make_streams(test_demos, "cut", 6, np.random.default_rng(4), HANDS)
    assert [s.sequence for s in other] != [s.sequence for s in a]
    units = unit_streams(test_demos, 0, 0, HANDS)
    assert set(units) == {"stream_cut", "stream_carried"}


def test_cut_boundaries_renew_every_track(test_demos: list) -> None:
    demos = [test_demos[0], test_demos[5], test_demos[10]]
    stream = chain_demos("s", demos, "cut", HANDS)
    spans = [(s.start, s.end) for s in _segments(stream)]
    for (a0, a1), (b0, b1) in itertools.pairwise(spans):
        assert not _ids(stream, a0, a1) & _ids(stream, b0, b1)
    for demo, (start, end) in zip(demos, spans, strict=True):  # the graphs, renumbered
        for kept, original in zip(
            stream.sequence.keyframes[start:end], demo.sequence.keyframes, strict=False
        ):
            assert [n.label for n in kept.nodes] == [n.label for n in original.nodes]
            assert len(kept.edges) == len(original.edges)


def test_carried_boundaries_keep_the_hand_and_the_objects_still_in_view(test_demos: list) -> None:
    first, second = test_demos[0], test_demos[7]
    stream = chain_demos("s", [first, second], "carried", HANDS)
    boundary = len(first.sequence.keyframes)
    last = stream.sequence.keyframes[boundary - 1]
    by_class: dict[str, list[int]] = {}
    for node in last.nodes:
        by_class.setdefault(node.label, []).append(node.id)
    hand_ids = {
        n.id for k in stream.sequence.keyframes[:boundary] for n in k.nodes if n.label in HANDS
    }
    later = stream.sequence.keyframes[boundary:]
    carried = _ids(stream, 0, boundary) & {n.id for k in later for n in k.nodes}
    assert carried, "a carried boundary keeps some track"
    for track in carried:
        label = next(n.label for k in later for n in k.nodes if n.id == track)
        assert track in by_class.get(label, []) or (label in HANDS and track in hand_ids)
    cut = chain_demos("s", [first, second], "cut", HANDS)
    assert not _ids(cut, 0, boundary) & _ids(cut, boundary, len(cut.sequence.keyframes))


def test_a_stream_keeps_the_first_demos_units(test_demos: list) -> None:
    pixels = next(d for d in test_demos if _spread(d.sequence.keyframes) > 10)
    metres = next(d for d in test_demos if _spread(d.sequence.keyframes) < 1)
    stream = chain_demos("s", [metres, pixels], "cut", HANDS)
    second = stream.sequence.keyframes[len(metres.sequence.keyframes) :]
    assert _spread(second) == pytest.approx(_spread(metres.sequence.keyframes), rel=1e-6)


def test_segmentation_metrics_on_answers_worked_out_by_hand() -> None:
    truth = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2, 2])
    assert segments_of(truth) == [(0, 0, 4), (1, 4, 8), (2, 8, 10)]
    perfect = stream_figures([truth], [truth], 3)
    assert perfect["keyframe"] == perfect["edit"] == perfect["f1@50"] == 1.0
    assert perfect["delay"] == 0 and perfect["segment_end"] == 1.0
    # Late by two keyframes at the first boundary, a flicker inside the last segment's run.
    answer = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 2])
    assert boundary_delays(answer, truth) == [(2, True), (1, True)]
    assert edit_score(answer, truth) == 1.0
    # Its segments' IoU with the true ones: 4/6, 2/5 and 1/2.
    assert overlap_counts(answer, truth, 0.25) == (3, 0, 0)
    assert overlap_counts(answer, truth, 0.5) == (2, 1, 1)
    assert overlap_counts(answer, truth, 0.75) == (0, 3, 3)
    flicker = np.array([0, 1, 0, 0, 1, 1, 1, 1, 2, 2])
    assert edit_score(flicker, truth) == pytest.approx(1 - 2 / 5)
    never = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    assert boundary_delays(never, truth) == [(0, True), (2, False)]
    figures = stream_figures([never], [truth], 3)
    assert figures["settled"] == 0.5 and figures["segment_end"] == pytest.approx(2 / 3)
    assert next_action([np.array([0, 0, 0, 1, 1, 1, 1, 2, 2, 2])], [truth], 1) == 1.0
    assert next_action([truth], [truth], 2) == 0.0


def test_a_chain_of_any_length_holds_a_bounded_state(test_demos: list) -> None:
    """Old tracks give their slots to new ones: never a refusal, never a bigger state."""
    featurizer = ChainFeaturizer(chain_spec())
    stream = chain_demos("long", test_demos * 3, "cut", HANDS)
    assert len({n.id for k in stream.sequence.keyframes for n in k.nodes}) > 200
    state = featurizer.initial_state()
    for keyframe in stream.sequence.keyframes:
        state = featurizer.step(state, keyframe)
        assert state.shape == (featurizer.state_size,)
    assert np.isfinite(featurizer.features(state)).all()
    crowded = Keyframe(nodes=[Node(id=i, label="Cup") for i in range(33)])
    with pytest.raises(FeaturizationError, match="more than 32 tracks in one keyframe"):
        featurizer.step(state, crowded)


def _stream_featurizer() -> ChainFeaturizer:
    return ChainFeaturizer(chain_spec(CHAIN_DEFAULT.with_overrides(**STREAM_OPTIONS)))


def test_the_stream_chain_lets_go_of_a_finished_demo(test_demos: list) -> None:
    featurizer = _stream_featurizer()
    first, second = test_demos[0], test_demos[9]
    stream = chain_demos("s", [first, second], "cut", HANDS)
    boundary = len(first.sequence.keyframes)
    old = _ids(stream, 0, boundary)
    state = featurizer.initial_state()
    frames = stream.sequence.keyframes
    forget = featurizer.spec.forget_after
    assert forget is not None
    for keyframe in frames[: boundary + forget + 1]:
        state = featurizer.step(state, keyframe)
    slots = featurizer._layout.views(state)["slots"]
    used = slots[:, COLUMN["used"]] > 0
    held = slots[used, COLUMN["id_hi"]] * 65536 + slots[used, COLUMN["id_lo"]]
    assert not {int(t) for t in held} & old
    # Every counter of the first demo has faded or been released; the new demo's are there.
    default = ChainFeaturizer(chain_spec())
    fresh = default.initial_state()
    for keyframe in frames:
        fresh = default.step(fresh, keyframe)
    assert default.features(fresh)[: default.num_features].sum() > 0


def test_the_stream_chain_ignores_units_and_repeats(test_demos: list) -> None:
    featurizer = _stream_featurizer()
    names = featurizer.feature_names
    assert featurizer.num_features == 2 * ChainFeaturizer(chain_spec()).num_features
    for demo in test_demos[::4]:
        rows = featurizer.sequence_features(demo.sequence.keyframes)
        for factor, shift in ((1000.0, 0.0), (0.01, 0.5), (37.5, -120.0)):
            moved = rescaled(demo, factor, shift).sequence.keyframes
            _assert_same_reading(featurizer.sequence_features(moved), rows, names, demo.name)
        twice = featurizer.sequence_features(repeat_every_keyframe(demo).sequence.keyframes)
        np.testing.assert_array_equal(twice[1::2], rows)
