"""Section 3 of issue 10: outputs do not depend on track ids or on list order.

Both models, every test demo of the fixed split: renumbering the track ids
(one random map per demo) or listing each keyframe's nodes and edges in
another order changes no probability by more than 1e-6.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

from training.data.labelled import LabelledSequence
from training.data.maniac import ACTIONS, load_maniac
from training.data.step_windows import collate_sequences, make_step_sequences
from training.evaluate import gnet_probabilities
from training.perturb import renumber_tracks, shuffle_lists
from training.recipe import recipe_for
from training.temporal_experiment import temporal_spec
from training.train import build_model
from training.train_temporal import TEMPORAL_DEFAULT, build_temporal

CLASSES = list(ACTIONS)
PERTURBATIONS: dict[str, Callable[[LabelledSequence, np.random.Generator], LabelledSequence]] = {
    "renumbered track ids": renumber_tracks,
    "nodes and edges reordered": shuffle_lists,
}


@pytest.fixture(scope="module")
def test_demos(data_root: Path) -> list[LabelledSequence]:
    return load_maniac(data_root)["test"]


def _temporal_outputs(model: torch.nn.Module, demos: list[LabelledSequence]) -> np.ndarray:
    spec = temporal_spec(TEMPORAL_DEFAULT)
    batch = collate_sequences(make_step_sequences(demos, spec, CLASSES))
    with torch.inference_mode():
        heads = model.forward_sequences(  # type: ignore[operator]
            batch.x, batch.edge_index, batch.edge_type, batch.graph_sizes, batch.lengths
        )
    return np.concatenate([h.exp().numpy() for h in heads], axis=1)


@pytest.mark.parametrize("perturbation", sorted(PERTURBATIONS))
def test_temporal_model_is_invariant(test_demos: list[LabelledSequence], perturbation: str) -> None:
    torch.manual_seed(0)
    model = build_temporal(TEMPORAL_DEFAULT, temporal_spec(TEMPORAL_DEFAULT), CLASSES).eval()
    rng = np.random.default_rng(1)
    changed = [PERTURBATIONS[perturbation](d, rng) for d in test_demos]
    assert changed[0].sequence != test_demos[0].sequence  # the perturbation did something
    before, after = _temporal_outputs(model, test_demos), _temporal_outputs(model, changed)
    assert before.shape == after.shape
    assert float(np.max(np.abs(before - after))) <= 1e-6


@pytest.mark.parametrize("perturbation", sorted(PERTURBATIONS))
def test_gnet_is_invariant(test_demos: list[LabelledSequence], perturbation: str) -> None:
    from training.data.maniac import maniac_spec

    recipe = recipe_for("maniac")
    spec = maniac_spec(
        position_features=recipe.position_features, relation_changes=recipe.relation_changes
    )
    torch.manual_seed(0)
    model = build_model(recipe, spec, CLASSES, heads=2).eval()
    rng = np.random.default_rng(2)
    changed = [PERTURBATIONS[perturbation](d, rng) for d in test_demos]
    before = gnet_probabilities(model, test_demos, spec)
    after = gnet_probabilities(model, changed, spec)
    for want, have in zip(before, after, strict=True):
        for head in want:
            assert float(np.max(np.abs(want[head] - have[head]))) <= 1e-6
