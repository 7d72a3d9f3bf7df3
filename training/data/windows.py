"""Labelled sequences to featurized windows, each with both heads' targets.

Windows are taken with stride 1 inside each sequence (never across two). The
recognition target of a window is the action at its last keyframe; the
prediction target is the recognition target of the window ``horizon`` steps
later in the same sequence, the last window's label carried to the end. In
MANIAC each demo is one action, so both equal the demo's label; in a stream of
several actions the prediction head learns what comes next.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from scene_graph import GraphArrays, InputSpec, featurize_window, sliding_windows
from training.data.labelled import LabelledSequence


@dataclass(frozen=True)
class Window:
    """One model input with its targets and where it came from."""

    graph: GraphArrays
    recognition: int
    prediction: int
    sequence_index: int  # position of the source sequence in the loader's list
    start: int
    stop: int  # keyframes [start, stop) of the source sequence
    num_keyframes: int  # length of the source sequence

    @property
    def observed_fraction(self) -> float:
        """How much of its sequence has been seen once this window is complete."""
        return self.stop / self.num_keyframes


def make_windows(
    sequences: Iterable[LabelledSequence],
    spec: InputSpec,
    classes: list[str],
    horizon: int = 1,
) -> list[Window]:
    """Featurize every stride-1 window of every sequence."""
    if horizon < 0:
        raise ValueError(f"horizon must be ≥ 0, got {horizon}")
    class_index = {name: i for i, name in enumerate(classes)}
    windows: list[Window] = []
    for index, labelled in enumerate(sequences):
        keyframes = labelled.sequence.keyframes
        spans = list(sliding_windows(len(keyframes), spec.window))
        targets = [class_index[labelled.labels[stop - 1]] for _, stop in spans]
        for i, (start, stop) in enumerate(spans):
            windows.append(
                Window(
                    graph=featurize_window(keyframes[start:stop], spec, first_index=start),
                    recognition=targets[i],
                    prediction=targets[min(i + horizon, len(spans) - 1)],
                    sequence_index=index,
                    start=start,
                    stop=stop,
                    num_keyframes=len(keyframes),
                )
            )
    return windows
