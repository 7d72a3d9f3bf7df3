"""The optional node position: read from MANIAC, featurized for models that need it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scene_graph import FeaturizationError, InputSpec, Keyframe, featurize_window
from training.data.maniac import load_maniac, maniac_spec


def _spec() -> InputSpec:
    return maniac_spec(node_positions=True)


def test_maniac_nodes_carry_measured_positions(data_root: Path) -> None:
    demos = [d for split in load_maniac(data_root).values() for d in split]
    nodes = [n for d in demos for k in d.sequence.keyframes for n in k.nodes]
    assert all(n.position is not None for n in nodes)
    xyz = np.array([n.position for n in nodes])
    # Depth-less segments (pixel coordinates, pos_Z = 0) were replaced by measured ones:
    # everything is within a few metres of the camera.
    assert np.abs(xyz[:, :2]).max() < 2.0 and xyz[:, 2].max() < 3.0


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
