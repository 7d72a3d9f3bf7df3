"""The segment chain (scene_graph/segment_chain.py, scene_graph/turnover.py): a plain chain
beside the fading ones, restarted where the scene's tracks turn over, on real MANIAC demos
and streams chained from them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scene_graph import Edge, Keyframe, Node
from scene_graph.chain import ChainFeaturizer
from scene_graph.chain_layout import COLUMN
from scene_graph.chain_spec import ChainSpec
from scene_graph.segment_chain import SegmentChainFeaturizer, chain_featurizer
from scene_graph.turnover import Turnover, changed_tracks
from training.data.labelled import LabelledSequence
from training.data.maniac import load_maniac
from training.families.chain import CHAIN_DEFAULT, MANIAC_HANDS, chain_spec
from training.families.segments import SEGMENT_OPTIONS
from training.perturb import repeat_every_keyframe, rescaled
from training.streams.chained import chain_demos

SPEC = chain_spec(CHAIN_DEFAULT.with_overrides(**SEGMENT_OPTIONS))


@pytest.fixture(scope="module")
def demos(data_root: Path) -> list[LabelledSequence]:
    return [d for split in load_maniac(data_root).values() for d in split]


@pytest.fixture(scope="module")
def featurizer() -> SegmentChainFeaturizer:
    made = chain_featurizer(SPEC)
    assert isinstance(made, SegmentChainFeaturizer)
    return made


def _one_per_action(demos: list[LabelledSequence], count: int) -> list[LabelledSequence]:
    by_action: dict[str, LabelledSequence] = {}
    for demo in demos:
        by_action.setdefault(demo.label, demo)
    return list(by_action.values())[:count]


def test_the_segment_chain_restarts_where_the_tracks_turn_over_and_reads_as_a_fresh_chain(
    demos: list[LabelledSequence], featurizer: SegmentChainFeaturizer
) -> None:
    stream = chain_demos("cut", _one_per_action(demos, 4), "cut", MANIAC_HANDS)
    frames = stream.sequence.keyframes
    states = featurizer.sequence_states(frames)
    labels = list(stream.labels)
    boundaries = [t for t in range(1, len(labels)) if labels[t] != labels[t - 1]]
    restarts = list(np.flatnonzero(featurizer.restarted(states)))
    assert restarts == boundaries  # every track of the next demo is new on a cut stream
    plain = featurizer.segment
    rows = featurizer.features_many(states)
    split = featurizer.stream_features
    for start, stop in zip([0, *boundaries], [*boundaries, len(frames)], strict=True):
        # The row holds its tracks in the slots the fading chains gave them, not in a fresh
        # chain's: the same features, but float sums taken over the slots in another order.
        alone = plain.sequence_features(frames[start:stop])
        np.testing.assert_allclose(rows[start:stop, split:-1], alone, rtol=1e-6, atol=1e-6)
        assert list(rows[start:stop, -1]) == list(range(1, stop - start + 1))
    # the fading chains read as they do without a segment chain beside them
    np.testing.assert_array_equal(
        rows[:, :split], featurizer.stream.sequence_features(frames), "stream columns"
    )


def test_a_single_demo_is_one_segment_read_as_the_chain_model_reads_it(
    demos: list[LabelledSequence], featurizer: SegmentChainFeaturizer
) -> None:
    # (the chain model with the segments model's rule for erratic tracks: the one real
    # track of MANIAC's that it reads as none, in Cutting_13, reads so in both)
    plain = ChainFeaturizer(chain_spec().model_copy(update={"erratic_onsets": SPEC.erratic_onsets}))
    split = featurizer.stream_features
    restarted = 0
    for demo in demos:
        frames = demo.sequence.keyframes
        states = featurizer.sequence_states(frames)
        if featurizer.restarted(states).any():
            restarted += 1
            continue
        rows = featurizer.features_many(states)[:, split:-1]
        np.testing.assert_array_equal(rows, plain.sequence_features(frames), demo.name)
    assert restarted <= len(demos) // 20, f"{restarted} of {len(demos)} demos restart"


def test_units_and_repeated_keyframes_change_nothing(
    demos: list[LabelledSequence], featurizer: SegmentChainFeaturizer
) -> None:
    stream = chain_demos("carried", _one_per_action(demos, 3), "carried", MANIAC_HANDS)
    states = featurizer.sequence_states(stream.sequence.keyframes)
    rows = featurizer.features_many(states)
    moved = rescaled(stream, 1000.0, 7.0).sequence.keyframes
    np.testing.assert_allclose(featurizer.sequence_features(moved), rows, atol=1e-4)
    twice = featurizer.sequence_states(repeat_every_keyframe(stream).sequence.keyframes)
    np.testing.assert_array_equal(featurizer.features_many(twice)[1::2], rows)
    assert list(featurizer.restarted(twice)[::2]) == list(featurizer.restarted(states))
    assert not featurizer.fresh(twice)[1::2].any()  # the repeats: no new evidence, no restart


def _keyframe(*ids: int) -> Keyframe:
    nodes = [Node(id=0, label="Hand")] + [Node(id=i, label="Bowl") for i in ids]
    return Keyframe(nodes=nodes, edges=[Edge(source=0, target=ids[0], relation="touching")])


@pytest.mark.parametrize(
    ("after", "new", "gone", "restart"),
    [
        ((3, 4), 2, 2, True),  # two objects for two others: the scene turned over
        ((1, 3), 1, 1, False),  # one swapped: too few changed (min_changed 3)
        ((1, 2, 3, 4), 2, 0, False),  # objects brought in, none gone
        ((3,), 1, 2, True),
    ],
)
def test_the_turnover_rule_counts_new_and_gone_tracks(
    after: tuple[int, ...], new: int, gone: int, restart: bool
) -> None:
    featurizer = SegmentChainFeaturizer(SPEC)
    stream = featurizer.stream
    state = featurizer.step(featurizer.initial_state(), _keyframe(1, 2))
    before = state[: stream.state_size]
    state = featurizer.step(state, _keyframe(*after))
    slots = stream.slots_of(before), stream.slots_of(state[: stream.state_size])
    assert changed_tracks(*slots) == (new, gone)
    assert Turnover().holds(*slots) == restart
    assert bool(featurizer.restarted(state[None])[0]) == restart


@pytest.mark.parametrize(
    ("before", "after", "one_way", "both_ways"),
    [
        ((1, 2, 3, 4, 5), (1,), True, False),  # four objects gone at once, none new
        ((1,), (1, 2, 3, 4, 5), True, False),  # four brought in at once, none gone
        ((1, 2, 3, 4), (1,), False, False),  # three gone: a scene tidied, not turned over
        ((1, 2), (1, 3, 4, 5), True, True),  # three new and one gone: the first rule's
    ],
)
def test_with_min_one_way_enough_tracks_coming_or_going_alone_restart_the_segment(
    before: tuple[int, ...], after: tuple[int, ...], one_way: bool, both_ways: bool
) -> None:
    rule = Turnover(min_one_way=4)
    frames = [_keyframe(*before), _keyframe(*after)]
    for spec, restart in (
        (SPEC.model_copy(update={"segment_chain": rule}), one_way),
        # without the field, only a turnover both ways restarts
        (SPEC.model_copy(update={"segment_chain": Turnover()}), both_ways),
    ):
        featurizer = SegmentChainFeaturizer(spec)
        assert featurizer.restarted(featurizer.sequence_states(frames)).tolist() == [
            False,
            restart,
        ]
    again = ChainSpec.model_validate_json(
        SPEC.model_copy(update={"segment_chain": rule}).model_dump_json()
    )
    assert again.segment_chain == rule
    with pytest.raises(ValueError, match="min_one_way"):
        Turnover(min_one_way=1)


def _objects(*ids: int, hand: bool) -> Keyframe:
    nodes = [Node(id=i, label="Bowl") for i in ids] + ([Node(id=0, label="Hand")] if hand else [])
    return Keyframe(nodes=nodes, edges=[])


@pytest.mark.parametrize(
    ("before", "after", "restart"),
    [
        ((1, 2), (1, 3), True),  # one object for another while no hand is there
        ((1,), (1, 2, 3), True),  # two brought in with no hand to bring them
        ((1, 2), (1, 2, 3), False),  # one: an object that had been out of view
        ((1, 2, 3), (1,), False),  # objects taken away: the hand may have just left
    ],
)
def test_with_min_handless_tracks_that_come_while_no_hand_is_there_restart_the_segment(
    before: tuple[int, ...], after: tuple[int, ...], restart: bool
) -> None:
    rule = Turnover(min_handless=2)
    featurizer = SegmentChainFeaturizer(SPEC.model_copy(update={"segment_chain": rule}))
    for hand, restarts in ((False, restart), (True, False)):  # with a hand: never by this
        frames = [_objects(*before, hand=True), _objects(*before, hand=hand)]
        frames.append(_objects(*after, hand=hand))
        got = featurizer.restarted(featurizer.sequence_states(frames)).tolist()
        assert got == [False, False, restarts], (hand, got)
    with pytest.raises(ValueError, match="min_handless needs hand_labels"):
        SPEC.model_validate(
            {**SPEC.model_dump(), "hand_labels": [], "segment_chain": rule.model_dump()}
        )


def test_a_track_back_after_its_chains_let_it_go_is_new_and_kept_by_the_segment() -> None:
    featurizer = SegmentChainFeaturizer(SPEC)
    stream = featurizer.stream
    assert SPEC.forget_after == 3
    hand, bowl, cup = Node(id=0, label="Hand"), Node(id=1, label="Bowl"), Node(id=2, label="Cup")
    touch = [Edge(source=0, target=1, relation="touching")]
    # the bowl is away for four keyframes (the fading chains let it go), then comes back
    # with a cup as the hand leaves: two new tracks and one gone, a turnover
    frames = [Keyframe(nodes=[hand, bowl], edges=touch)]
    # (the hand moves: a keyframe that repeats the one before moves no chain)
    moving = [Node(id=0, label="Hand", position=(float(t), 0.0, 0.0)) for t in range(4)]
    frames += [Keyframe(nodes=[node], edges=[]) for node in moving]
    frames += [Keyframe(nodes=[bowl, cup], edges=[])]
    state, before = featurizer.initial_state(), []
    for keyframe in frames:
        before.append(state[: stream.state_size])
        state = featurizer.step(state, keyframe)
    held = stream.slots_of(before[-1])[:, COLUMN["used"]]
    assert held.sum() == 1  # the hand's: the bowl was let go
    after = stream.slots_of(state[: stream.state_size])
    assert changed_tracks(stream.slots_of(before[-1]), after) == (2, 1)
    assert featurizer.restarted(state[None])[0]
    # and before the turnover, the segment chain kept the bowl's history as the plain chain
    # does (it never lets a track of its segment go)
    plain = featurizer.segment
    states = featurizer.sequence_states(frames[:-1])
    np.testing.assert_allclose(
        featurizer.features_many(states)[:, featurizer.stream_features : -1],
        plain.sequence_features(frames[:-1]),
        rtol=1e-6,
        atol=1e-6,
    )
    assert (
        featurizer.segment.slots_of(states[-1, featurizer.stream.state_size :])[
            :, COLUMN["used"]
        ].sum()
        == 2
    )


def test_the_rule_is_stored_with_the_spec_and_bad_rules_are_refused() -> None:
    again = ChainSpec.model_validate_json(SPEC.model_dump_json())
    rule = Turnover(min_new=1, min_gone=1, min_changed=3, min_one_way=4, min_handless=2)
    assert again.segment_chain == rule
    with pytest.raises(ValueError, match="min_changed"):
        ChainSpec.model_validate({**SPEC.model_dump(), "segment_chain": {"min_changed": 1}})
    with pytest.raises(ValueError, match="needs a spec with segment_chain"):
        SegmentChainFeaturizer(chain_spec())
    featurizer = SegmentChainFeaturizer(SPEC)
    with pytest.raises(ValueError, match=f"float32 \\[{featurizer.state_size}\\]"):
        featurizer.step(np.zeros(3, dtype=np.float32), _keyframe(1))


def test_the_forests_train_on_segments_cut_both_ways_and_on_every_track_they_are_served_less(
    demos: list[LabelledSequence], monkeypatch: pytest.MonkeyPatch
) -> None:
    import training.families.chain as chain

    recipe = CHAIN_DEFAULT.with_overrides(**SEGMENT_OPTIONS)
    assert SPEC.segment_chain == Turnover(min_one_way=4, min_handless=2)
    assert SPEC.erratic_onsets == 5
    assert not recipe.extra_restarts_in_training and not recipe.erratic_in_training
    seen: list[ChainSpec] = []

    class Seen(Exception):
        pass

    def featurize_aged(featurizer: SegmentChainFeaturizer, sequences: object) -> None:
        seen.append(featurizer.spec)
        raise Seen

    monkeypatch.setattr(chain, "featurize_aged", featurize_aged)
    picked = _one_per_action(demos, 8)
    classes = sorted({d.label for d in picked})
    for restarts in (False, True):
        for erratic in (False, True):
            flags = {"extra_restarts_in_training": restarts, "erratic_in_training": erratic}
            with pytest.raises(Seen):
                chain.fit(recipe.with_overrides(**flags), SPEC, classes, picked, 0)
            rule = SPEC.segment_chain if restarts else Turnover()
            onsets = SPEC.erratic_onsets if erratic else None
            assert seen[-1] == SPEC.model_copy(
                update={"segment_chain": rule, "erratic_onsets": onsets}
            )
