"""The optional node position: read from MANIAC, featurized for models that need it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scene_graph import FeaturizationError, InputSpec, Keyframe, featurize_window
from training.data.labelled import LabelledSequence
from training.data.maniac import load_maniac, maniac_spec


def _spec() -> InputSpec:
    return maniac_spec(node_positions=True)


def test_maniac_nodes_carry_measured_positions(data_root: Path) -> None:
    demos = [d for split in load_maniac(data_root).values() for d in split]
    nodes = [n for d in demos for k in d.sequence.keyframes for n in k.nodes]
    assert all(n.position is not None for n in nodes)
    # A demo is in one unit: pixels with Z = 0 throughout (43 demos, every HIDING), or
    # metres, where a depth-less segment took a measured position of its track.
    pixels: list[tuple[LabelledSequence, np.ndarray]] = []
    metres: list[tuple[LabelledSequence, np.ndarray]] = []
    for demo in demos:
        xyz = np.array([n.position for k in demo.sequence.keyframes for n in k.nodes])
        (pixels if np.all(xyz[:, 2] == 0) else metres).append((demo, xyz))
    assert len(pixels) == 43
    assert {d.label for d, _ in pixels} >= {"hiding", "put_on_top", "pushing"}
    assert all(np.abs(xyz[:, :2]).max() > 20 for _, xyz in pixels)
    assert all(np.abs(xyz[:, :2]).max() < 2.0 and xyz[:, 2].min() > 0 for _, xyz in metres)
    assert sum(d.label == "hiding" for d, _ in pixels) == 15


def test_positions_are_appended_relative_to_the_window_mean() -> None:
    keyframe = Keyframe.model_validate(
        {
            "nodes": [
                {"id": 1, "label": "Hand", "position": [0.0, 1.0, 2.0]},
                {"id": 2, "label": "Cup", "position": [1.0, 1.0, 0.0]},
            ],
            "edges": [{"source": 1, "target": 2, "relation": "touching"}],
        }
    )
    spec = _spec()
    graph = featurize_window([keyframe], spec)
    assert graph.x.shape[1] == spec.num_node_features == len(spec.object_labels) + 3
    np.testing.assert_allclose(graph.x[:, -3:], [[-0.5, 0.0, 1.0], [0.5, 0.0, -1.0]])


def test_a_model_that_needs_positions_names_the_missing_field() -> None:
    keyframe = Keyframe.model_validate(
        {"nodes": [{"id": 1, "label": "Hand", "position": [0, 0, 1]}, {"id": 2, "label": "Cup"}]}
    )
    with pytest.raises(FeaturizationError) as caught:
        featurize_window([keyframe], _spec(), first_index=3)
    assert caught.value.field == "keyframes[3].nodes[1].position"
    # A model without positions accepts the same keyframe.
    assert featurize_window([keyframe], maniac_spec()).num_nodes == 2


def test_positions_must_be_three_finite_numbers() -> None:
    for bad in ([0, 1], [0, 1, float("nan")], [0, 1, 2, 3]):
        with pytest.raises(ValueError, match="position"):
            Keyframe.model_validate({"nodes": [{"id": 1, "label": "Hand", "position": bad}]})
