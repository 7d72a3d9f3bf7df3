"""The event-chain featurization on the real MANIAC demos: the incremental state against a
from-scratch reading of every prefix, its invariances, and its refusals."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scene_graph import Edge, FeaturizationError, Keyframe, Node
from scene_graph.chain import ChainFeaturizer
from scene_graph.chain_layout import COLUMN
from scene_graph.chain_spec import ROLES, ChainSpec
from tests.chain_reference import reference_features
from training.data.labelled import LabelledSequence
from training.data.maniac import load_maniac
from training.families.chain import CHAIN_DEFAULT, MANIAC_HANDS, chain_spec
from training.families.stream import STREAM_OPTIONS
from training.perturb import (
    add_spurious_object,
    renumber_tracks,
    repeat_every_keyframe,
    rescaled,
    shuffle_lists,
    without_positions,
)
from training.streams.chained import make_streams


@pytest.fixture(scope="module")
def demos(data_root: Path) -> list[LabelledSequence]:
    return [d for split in load_maniac(data_root).values() for d in split]


@pytest.fixture(scope="module")
def featurizer() -> ChainFeaturizer:
    return ChainFeaturizer(chain_spec())


def _reference_rows(demo: LabelledSequence, spec: ChainSpec, names: list[str]) -> np.ndarray:
    frames = demo.sequence.keyframes
    rows = []
    for t in range(len(frames)):
        found = reference_features(frames[: t + 1], spec)
        assert set(found) <= set(names), sorted(set(found) - set(names))[:5]
        rows.append([found.get(n, 0.0) for n in names])
    return np.array(rows, dtype=np.float32)


@pytest.mark.slow
def test_the_update_equals_the_prefix_read_from_scratch_on_every_prefix(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    names = featurizer.feature_names
    for demo in demos:
        rows = featurizer.sequence_features(demo.sequence.keyframes)
        np.testing.assert_array_equal(
            rows, _reference_rows(demo, featurizer.spec, names), demo.name
        )


@pytest.mark.slow
def test_the_update_equals_the_reference_on_perturbed_demos_and_without_classes(
    demos: list[LabelledSequence],
) -> None:
    rng = np.random.default_rng(0)
    spec = chain_spec()
    roles_only = ChainFeaturizer(spec.model_copy(update={"object_classes": False}))
    featurizer = ChainFeaturizer(spec)
    for demo in demos[::10]:
        for variant in (
            add_spurious_object(demo, rng, spec.object_labels, "touching"),
            repeat_every_keyframe(demo),
            without_positions(demo),
        ):
            for f in (featurizer, roles_only):
                rows = f.sequence_features(variant.sequence.keyframes)
                want = _reference_rows(variant, f.spec, f.feature_names)
                np.testing.assert_array_equal(rows, want, variant.name)


def test_every_demo_reads_roles_and_events(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    names = featurizer.feature_names
    finals = np.stack([featurizer.sequence_features(d.sequence.keyframes)[-1] for d in demos])
    assert finals.shape == (120, featurizer.num_features) and np.all(np.isfinite(finals))
    tracks = {role: finals[:, names.index(f"tracks.{role}")] for role in ("hand", "manipulated")}
    # Uncover_12 has no hand segment; every other demo has a hand, and a touched object.
    assert np.sum(tracks["hand"] == 0) == 1 and np.sum(tracks["manipulated"] > 0) >= 115
    # The 43 demos in pixels get geometry as the ones in metres do.
    moves = [i for i, n in enumerate(names) if n.startswith(("vertical.", "motion."))]
    assert np.all(finals[:, moves].sum(axis=1) > 0)


def _assert_same_reading(got: np.ndarray, want: np.ndarray, names: list[str], what: str) -> None:
    """Counters equal exactly; the displacements (differences of float32 coordinates over the
    scale) within 1e-4 of the scene's size."""
    ratio = np.array([n.endswith((".dx", ".dy", ".path")) for n in names])
    np.testing.assert_array_equal(got[:, ~ratio], want[:, ~ratio], what)
    np.testing.assert_allclose(got[:, ratio], want[:, ratio], rtol=1e-4, atol=1e-4, err_msg=what)


def test_unit_scale_and_origin_change_nothing(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    names = featurizer.feature_names
    for demo in demos[::3]:
        base = featurizer.sequence_features(demo.sequence.keyframes)
        # (The state keeps positions as float32: an origin far outside the scene costs digits.)
        for factor, shift in ((1000.0, 0.0), (0.01, 0.5), (37.5, -120.0)):
            moved = rescaled(demo, factor, shift).sequence.keyframes
            _assert_same_reading(featurizer.sequence_features(moved), base, names, demo.name)


def _xyz(node: Node) -> tuple[float, float, float]:
    assert node.position is not None
    return node.position


def _as_pixels(demo: LabelledSequence) -> LabelledSequence:
    """A demo in metres as a camera would give it in pixels: u = f x / z̄ + c, v likewise,
    z = 0 (weak perspective at the demo's mean depth, the affine part of the projection)."""
    xyz = {id(n): n.position for k in demo.sequence.keyframes for n in k.nodes}
    assert all(p is not None for p in xyz.values())
    depth = float(np.mean([p[2] for p in xyz.values() if p is not None]))
    frames = [
        Keyframe(
            nodes=[
                replace(
                    n,
                    position=(
                        525.0 * _xyz(n)[0] / depth + 319.5,
                        525.0 * _xyz(n)[1] / depth + 239.5,
                        0.0,
                    ),
                )
                for n in k.nodes
            ],
            edges=k.edges,
        )
        for k in demo.sequence.keyframes
    ]
    return LabelledSequence(
        demo.name, demo.split, demo.sequence.model_copy(update={"keyframes": frames}), demo.labels
    )


def test_a_demo_in_the_other_unit_reads_the_same(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    metric = [d for d in demos if any(_xyz(n)[2] > 0 for n in d.sequence.keyframes[0].nodes)]
    assert len(metric) == 77
    for demo in metric[::4]:
        base = featurizer.sequence_features(demo.sequence.keyframes)
        pixels = featurizer.sequence_features(_as_pixels(demo).sequence.keyframes)
        _assert_same_reading(pixels, base, featurizer.feature_names, demo.name)


def test_track_ids_and_list_order_change_nothing(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    rng = np.random.default_rng(1)
    for demo in demos[::6]:
        base = featurizer.sequence_features(demo.sequence.keyframes)
        for variant in (renumber_tracks(demo, rng), shuffle_lists(demo, rng)):
            got = featurizer.sequence_features(variant.sequence.keyframes)
            _assert_same_reading(got, base, featurizer.feature_names, demo.name)


def _states(featurizer: ChainFeaturizer, keyframes: list[Keyframe]) -> np.ndarray:
    state, states = featurizer.initial_state(), []
    for keyframe in keyframes:
        state = featurizer.step(state, keyframe)
        states.append(state)
    return np.stack(states)


@pytest.mark.parametrize("options", [{}, STREAM_OPTIONS], ids=["chain", "stream"])
def test_a_state_reads_the_same_alone_and_among_others(
    demos: list[LabelledSequence], options: dict[str, object]
) -> None:
    """``/predict`` reads every keyframe's state of a sequence in one pass, training reads a
    whole demo's: each row must be what the state alone gives, bit for bit (a tree's split
    sees the last bit), whatever else is read beside it. Over every demo (some hold eight
    tools and more) and carried streams (decaying counters, a context chain, tracks let
    go), each sequence's rows alone, and the rows of many sequences together."""
    featurizer = ChainFeaturizer(chain_spec(CHAIN_DEFAULT.with_overrides(**options)))
    rng = np.random.default_rng(11)
    sequences = [d.sequence.keyframes for d in demos]
    sequences += [
        s.sequence.keyframes for s in make_streams(demos, "carried", 8, rng, MANIAC_HANDS)
    ]
    every = [_states(featurizer, keyframes) for keyframes in sequences]
    alone = np.stack([featurizer.features(state) for states in every for state in states])
    apart = np.concatenate([featurizer.features_many(states) for states in every])
    np.testing.assert_array_equal(apart, alone)
    starts = np.cumsum([0, *map(len, every)])
    picked = range(0, len(every), 7)
    together = featurizer.features_many(np.concatenate([every[i] for i in picked]))
    want = np.concatenate([alone[starts[i] : starts[i + 1]] for i in picked])
    np.testing.assert_array_equal(together, want)
    with pytest.raises(ValueError, match=r"expected float32 \[N, "):
        featurizer.features_many(every[0][:, :-1])


@pytest.mark.parametrize("decays", [(0.8, 0.97), (1.0, 0.9)], ids=["both-fade", "context-fades"])
def test_a_context_chain_reads_as_that_chain_alone(
    demos: list[LabelledSequence], decays: tuple[float, float]
) -> None:
    """The two chains are stepped as two rows of one state (found once, faded apart): each
    must read what a featurizer of that one chain gives, on demos and carried streams."""
    decay, context = decays

    def featurizer(**chains: float | None) -> ChainFeaturizer:
        options = {**STREAM_OPTIONS, "decay": decay, **chains}
        return ChainFeaturizer(chain_spec(CHAIN_DEFAULT.with_overrides(**options)))

    both = featurizer(context_decay=context)
    alone = [featurizer(context_decay=None), featurizer(decay=context, context_decay=None)]
    rng = np.random.default_rng(5)
    picked = demos[::6]
    for sequence in [*picked, *make_streams(picked, "carried", 4, rng, MANIAC_HANDS)]:
        keyframes = sequence.sequence.keyframes
        apart = np.concatenate([f.sequence_features(keyframes) for f in alone], axis=1)
        np.testing.assert_array_equal(both.sequence_features(keyframes), apart, sequence.name)


def test_a_keyframe_sent_twice_is_no_event(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    for demo in demos[::5]:
        base = featurizer.sequence_features(demo.sequence.keyframes)
        twice = featurizer.sequence_features(repeat_every_keyframe(demo).sequence.keyframes)
        np.testing.assert_array_equal(twice[1::2], base)
        np.testing.assert_array_equal(twice[0::2], base)


def test_without_positions_it_still_reads_contacts_births_and_classes(
    demos: list[LabelledSequence], featurizer: ChainFeaturizer
) -> None:
    names = featurizer.feature_names
    demo = demos[0]
    rows = featurizer.sequence_features(without_positions(demo).sequence.keyframes)
    base = featurizer.sequence_features(demo.sequence.keyframes)
    geometric = np.array([n.split(".")[0] in GEOMETRIC for n in names])
    assert np.all(rows[:, geometric] == 0) and np.any(base[:, geometric] != 0)
    # The events are the same; counts of keyframes are not, since a keyframe in which only
    # positions moved is, without positions, the previous one again.
    events = np.array([n.split(".")[0] in EVENTS for n in names])
    np.testing.assert_array_equal(rows[-1, events], base[-1, events])
    assert rows[-1, events].sum() > 20


EVENTS = {"onsets", "offsets", "births", "deaths", "tracks", "late", "class", "touch_onsets"}


GEOMETRIC = {
    "vertical",
    "vertical_now",
    "distance",
    "distance_now",
    "motion",
    "motion_now",
    "tool",
    "manipulated",
    "support",
}


def test_bad_keyframes_name_the_field(featurizer: ChainFeaturizer) -> None:
    state = featurizer.initial_state()
    good = Keyframe(nodes=[Node(id=1, label="Hand"), Node(id=2, label="Cup")])
    state = featurizer.step(state, good)
    with pytest.raises(FeaturizationError) as caught:
        featurizer.step(state, Keyframe(nodes=[Node(id=1, label="Dog")]))
    assert caught.value.field == "keyframes[1].nodes[0].label"
    assert "Hand" in (caught.value.allowed or [])
    unknown = Keyframe(nodes=good.nodes, edges=[Edge(source=1, target=2, relation="near")])
    with pytest.raises(FeaturizationError) as caught:
        featurizer.step(state, unknown)
    assert caught.value.field == "keyframes[1].edges[0].relation"
    many = Keyframe(nodes=[Node(id=i, label="Cup") for i in range(33)])
    with pytest.raises(FeaturizationError, match="more than 32 tracks in one keyframe") as caught:
        featurizer.step(featurizer.initial_state(), many)
    assert caught.value.field == "keyframes[0].nodes[32].id"
    with pytest.raises(ValueError, match="state"):
        featurizer.step(np.zeros(3, dtype=np.float32), good)


def test_the_spec_refuses_roles_outside_its_vocabulary() -> None:
    with pytest.raises(ValueError, match="hand_labels"):
        ChainSpec(object_labels=["Cup"], relations=["touching"], hand_labels=["Hand"])
    with pytest.raises(ValueError, match="both hand and tool"):
        ChainSpec(
            object_labels=["Hand"],
            relations=["touching"],
            hand_labels=["Hand"],
            tool_labels=["Hand"],
        )


def _scene(ghost: bool) -> list[Keyframe]:
    """A hand cutting on a plate, every keyframe another; with ``ghost``, a track that
    touches another of the four real nodes at every keyframe."""
    names = {0: "Hand", 1: "Knife", 2: "Cucumber", 3: "Plate"}
    # the knife held, the cucumber on the plate, the knife touching it at every other
    # keyframe (brief contacts again and again, with one partner: not erratic)
    contacts = [[(0, 1), (2, 3)], [(0, 1), (1, 2), (2, 3)]]
    frames = []
    for t in range(12):
        nodes = [Node(id=i, label=label) for i, label in names.items()]
        edges = [Edge(source=a, target=b, relation="touching") for a, b in contacts[t % 2]]
        if ghost:
            nodes.append(Node(id=9, label="Bowl"))
            edges.append(Edge(source=(t * 3) % 4, target=9, relation="touching"))
        frames.append(Keyframe(nodes=nodes, edges=edges))
    return frames


def test_a_ghost_that_touches_a_new_partner_at_every_keyframe_is_read_as_no_track(
    demos: list[LabelledSequence],
) -> None:
    spec = chain_spec().model_copy(update={"erratic_onsets": 5})
    erratic, plain = ChainFeaturizer(spec), ChainFeaturizer(chain_spec())
    ghosted = erratic.sequence_states(_scene(ghost=True))
    roles = [erratic.roles(state)[4] for state in ghosted]  # the ghost's slot
    # touched by the hand first, it passes for the manipulated object; from its fifth
    # onset it is no track, and the scene reads as without it, as without the rule
    assert roles == [ROLES.index("manipulated")] * 4 + [-1] * 8
    np.testing.assert_array_equal(
        erratic.features_many(ghosted)[4:], plain.sequence_features(_scene(ghost=False))[4:]
    )
    assert not np.array_equal(
        plain.sequence_features(_scene(ghost=True))[4:],
        plain.sequence_features(_scene(ghost=False))[4:],
    )
    # on MANIAC's demos, the spurious object of training/perturb.py: read as no track by
    # the end of most, and real tracks are erratic in few
    rng = np.random.default_rng(0)
    read_as_none = unchanged = 0
    for demo in demos[::6]:
        frames = demo.sequence.keyframes
        same = erratic.sequence_features(frames) == plain.sequence_features(frames)
        unchanged += int(same.all())
        spurious = add_spurious_object(demo, rng, spec.object_labels, "touching")
        last = erratic.sequence_states(spurious.sequence.keyframes)[-1]
        slots = erratic.slots_of(last)
        ids = slots[:, COLUMN["id_hi"]].astype(np.int64) * 65536 + slots[:, COLUMN["id_lo"]]
        ghost = 1 + max(n.id for k in frames for n in k.nodes)
        slot = int(np.flatnonzero((ids == ghost) & (slots[:, COLUMN["used"]] > 0))[0])
        read_as_none += int(erratic.roles(last)[slot] == -1)
    assert read_as_none >= 12 and unchanged >= 19, (read_as_none, unchanged)  # of 20 (15, 20)
