"""A sequence of scene graphs with the action label of every keyframe."""

from __future__ import annotations

from dataclasses import dataclass

from scene_graph import Sequence


@dataclass(frozen=True)
class LabelledSequence:
    """One demonstration (MANIAC) or one graph (MSRC-9, a single keyframe).

    ``labels[k]`` is the action shown at keyframe ``k``. MANIAC demos show one
    action throughout; per-keyframe labels keep streams of several actions
    expressible without changing the windowing code.
    """

    name: str
    split: str
    sequence: Sequence
    labels: tuple[str, ...]
    keyframe_ids: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if len(self.labels) != len(self.sequence.keyframes):
            raise ValueError(
                f"{self.name}: {len(self.labels)} labels for "
                f"{len(self.sequence.keyframes)} keyframes"
            )

    @property
    def label(self) -> str:
        """The sequence's action: the most frequent keyframe label."""
        return max(set(self.labels), key=self.labels.count)
