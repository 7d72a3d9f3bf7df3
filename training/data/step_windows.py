"""Labelled sequences to the windows a sequence model reads: one per keyframe.

At keyframe ``t`` a live client has seen keyframes ``0 … t``; the sequence
model's step gets the newest window of them, keyframes ``max(0, t-W+1) … t``,
featurized exactly as GNet's windows (a short window at the start). Unlike
:func:`training.data.windows.make_windows` (full windows only) there is one
window per keyframe, so the model answers after every keyframe.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from scene_graph import GraphArrays, InputSpec, batch_graphs, featurize_window
from training.data.labelled import LabelledSequence


@dataclass(frozen=True)
class StepSequence:
    """One demo as the sequence model sees it, with both heads' targets per keyframe."""

    windows: list[GraphArrays]
    recognition: np.ndarray  # [K] class index of keyframe t's action
    prediction: np.ndarray  # [K] class index of keyframe t + horizon's action (clamped)
    name: str
    source: LabelledSequence | None = None  # what it was made from (for augmentation)

    @property
    def label(self) -> int:
        return int(np.bincount(self.recognition).argmax())

    def __len__(self) -> int:
        return len(self.windows)


def step_windows(keyframes: Sequence, spec: InputSpec) -> list[GraphArrays]:
    """The newest window at every keyframe of one sequence."""
    return [
        featurize_window(
            keyframes[max(0, t - spec.window + 1) : t + 1], spec, max(0, t - spec.window + 1)
        )
        for t in range(len(keyframes))
    ]


def make_step_sequences(
    sequences: Iterable[LabelledSequence], spec: InputSpec, classes: list[str], horizon: int = 1
) -> list[StepSequence]:
    class_index = {name: i for i, name in enumerate(classes)}
    out = []
    for labelled in sequences:
        targets = np.array([class_index[label] for label in labelled.labels], dtype=np.int64)
        ahead = np.minimum(np.arange(len(targets)) + horizon, len(targets) - 1)
        out.append(
            StepSequence(
                step_windows(labelled.sequence.keyframes, spec),
                targets,
                targets[ahead],
                labelled.name,
                labelled,
            )
        )
    return out


@dataclass(frozen=True)
class SequenceBatch:
    """Several whole sequences' windows laid end to end, sequence by sequence."""

    x: Tensor
    edge_index: Tensor
    edge_type: Tensor
    graph_sizes: Tensor
    lengths: Tensor  # [B] keyframes per sequence
    recognition: Tensor  # [sum(lengths)]
    prediction: Tensor
    step_weight: Tensor  # [sum(lengths)]: 1 / length, so every sequence weighs the same


def collate_sequences(sequences: Sequence[StepSequence]) -> SequenceBatch:
    graph = batch_graphs([w for s in sequences for w in s.windows])
    lengths = torch.tensor([len(s) for s in sequences])
    return SequenceBatch(
        x=torch.from_numpy(graph.x),
        edge_index=torch.from_numpy(graph.edge_index),
        edge_type=torch.from_numpy(graph.edge_type),
        graph_sizes=torch.from_numpy(graph.graph_sizes),
        lengths=lengths,
        recognition=torch.from_numpy(np.concatenate([s.recognition for s in sequences])),
        prediction=torch.from_numpy(np.concatenate([s.prediction for s in sequences])),
        step_weight=torch.repeat_interleave(1.0 / lengths.to(torch.float32), lengths),
    )
