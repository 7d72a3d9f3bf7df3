"""The scene-graph contract shared by training and serving.

``schema``     pydantic models of a keyframe and of a sequence of keyframes.
``spec``       what featurization needs to know about a model's inputs.
``featurize``  the one numpy path from a sequence to model input arrays.

Nothing here imports torch, so the service can depend on it freely.
"""

from scene_graph.featurize import (
    GraphArrays,
    batch_graphs,
    featurize_last_window,
    featurize_window,
    sliding_windows,
)
from scene_graph.schema import Edge, Keyframe, Node, Segment, Sequence, Source
from scene_graph.spec import FeaturizationError, InputSpec

__all__ = [
    "Edge",
    "FeaturizationError",
    "GraphArrays",
    "InputSpec",
    "Keyframe",
    "Node",
    "Segment",
    "Sequence",
    "Source",
    "batch_graphs",
    "featurize_last_window",
    "featurize_window",
    "sliding_windows",
]
