"""The young reliabilities (training/families/reliability.py): each action's share right where
it leads a young segment, estimated on training demos that the forests answering them never
saw, and stored with the decoder that uses them."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import training.families.reliability as reliability
from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS, load_maniac
from training.families.chain import CHAIN_DEFAULT, chain_spec, fit
from training.families.reliability import deal, segment_ages
from training.families.segments import SEGMENT_OPTIONS

CLASSES = list(ACTIONS)


def test_a_segment_ages_with_fresh_keyframes_and_starts_again_where_its_chain_restarts() -> None:
    fresh = np.array([True, True, False, True, True, True, False, True])
    restarted = np.array([False, False, False, False, True, False, False, False])
    assert list(segment_ages(fresh, restarted)) == [0, 1, 1, 2, 0, 1, 1, 2]


def test_demos_are_dealt_by_class_evenly_and_the_same_for_a_seed(
    demos: list[LabelledSequence],
) -> None:
    part = deal(demos, 3, seed=4)
    assert np.array_equal(part, deal(demos, 3, seed=4))
    assert not np.array_equal(part, deal(demos, 3, seed=5))
    for label in CLASSES:
        counts = Counter(int(p) for p, d in zip(part, demos, strict=True) if d.label == label)
        assert max(counts.values()) - min(counts.values()) <= 1 and len(counts) == 3


@pytest.fixture(scope="module")
def demos(data_root: Path) -> list[LabelledSequence]:
    training = load_maniac(data_root)["training"]
    return [d for label in CLASSES for d in [x for x in training if x.label == label][:3]]


def test_each_part_is_answered_by_forests_grown_without_it_and_the_table_is_served(
    demos: list[LabelledSequence], monkeypatch: pytest.MonkeyPatch
) -> None:
    recipe = CHAIN_DEFAULT.with_overrides(
        **{**SEGMENT_OPTIONS, "training_streams": 2, "trees": 6, "segment_trees": 6}
    )
    assert (recipe.young_keyframes, recipe.reliability_floor, recipe.reliability_parts) == (
        4,
        0.4,
        3,
    )
    grown: list[set[str]] = []
    samples_of = reliability.samples_of

    def recorded(rows: Any, sequences: Any, classes: Any, horizon: int) -> Any:
        grown.append({s.name for s in sequences})
        return samples_of(rows, sequences, classes, horizon)

    monkeypatch.setattr(reliability, "samples_of", recorded)
    trained = fit(recipe, chain_spec(recipe), CLASSES, demos, seed=0)
    part = deal(demos, 3, seed=0)
    assert len(grown) == 3
    for p, names in enumerate(grown):
        held = {d.name for d, q in zip(demos, part, strict=True) if q == p}
        # the other parts' demos and their copies (same names), no stream (it mixes parts)
        assert names == {d.name for d in demos} - held
    decoding = trained.spec.segments
    assert decoding is not None and decoding.young_keyframes == 4
    assert decoding.reliability_floor == 0.4
    table = np.array(decoding.young_reliability)
    assert table.shape == (len(CLASSES), 4) and np.all((table > 0) & (table < 1))
    assert len(np.unique(table)) > 4  # estimated, not the prior of one hit in two
    # stored in the spec the model is published with, so the service decodes with it
    assert type(decoding).model_validate_json(decoding.model_dump_json()) == decoding
