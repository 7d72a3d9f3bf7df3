"""The input spec of the event-chain family (``chain``): what its featurization reads.

Plain data stored with every ``chain`` model, so that the service builds
exactly the features the model was trained on. Unlike the graph families'
:class:`~scene_graph.spec.InputSpec` there is no window: the featurization
keeps a fixed-size state over the whole sequence (:mod:`scene_graph.chain`).
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from scene_graph.segments import SegmentDecoding
from scene_graph.spec import InputSpec
from scene_graph.turnover import Turnover

ROLES = ("hand", "tool", "manipulated", "support", "other")
ERRATIC_HOLD = 1.5  # keyframes in contact per onset, at most, of an erratic track
ERRATIC_PARTNERS = 4  # the tracks it began a contact with, at least


class ChainSpec(BaseModel):
    """Vocabularies, roles and the thresholds of the geometric relations.

    ``hand_labels`` and ``tool_labels`` fix two roles by class; the manipulated
    object and its support are found from contacts (:mod:`scene_graph.chain`).
    Positions are read only after per-sequence normalisation, and only their
    image-plane ``x, y``: a demo in pixels (``z = 0``) and one in metres give
    the same relations. ``near``, ``level`` and ``still`` are in units of that
    per-sequence scale.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    object_labels: list[str] = Field(min_length=1)
    relations: list[str] = Field(min_length=1, max_length=8)
    null_relations: list[str] = Field(default_factory=list)
    hand_labels: list[str] = Field(default_factory=list)
    tool_labels: list[str] = Field(default_factory=list)
    object_classes: bool = Field(
        default=True,
        description="Features name object classes; off, the model sees roles only.",
    )
    positions: bool = Field(
        default=True,
        description="Geometric relations from node positions, where a node has one.",
    )
    max_tracks: int = Field(
        default=32,
        ge=2,
        le=64,
        description="Tracks the state holds at once; a new track takes the slot of the one "
        "longest gone when every slot is held.",
    )
    decay: float = Field(
        default=1.0,
        gt=0,
        le=1,
        description="Each keyframe multiplies every event counter by this (1: a chain that "
        "counts from the sequence's start; below 1: recent events weigh most, so an action "
        "that has finished fades from a continuous stream).",
    )
    context_decay: float | None = Field(
        default=None,
        gt=0,
        le=1,
        description="A second chain beside the first, decaying by this (slower) factor, "
        "whose features are appended as context.*: what has been going on for a while, "
        "beside what has just happened (None: one chain).",
    )
    forget_after: int | None = Field(
        default=None,
        ge=1,
        description="A track absent this many keyframes is let go with its pairs' counters "
        "(None: kept until its slot is needed).",
    )
    segments: SegmentDecoding | None = Field(
        default=None,
        description="The recognition head's answer decoded into segments "
        "(scene_graph.segments): steady inside a segment, its start and the last ended one "
        "in every answer (None: the answer is each keyframe's most probable action).",
    )
    segment_chain: Turnover | None = Field(
        default=None,
        description="A segment chain beside the others: counting from the sequence's start "
        "(no fading, no forgetting) but restarted where the scene's tracks turn over "
        "(scene_graph.turnover), its features appended as segment.* with the keyframes it "
        "has read (None: no segment chain).",
    )
    erratic_onsets: int | None = Field(
        default=None,
        ge=2,
        description="A track with at least this many contact onsets, with "
        f"{ERRATIC_PARTNERS} partners or more, its contacts lasting {ERRATIC_HOLD:g} "
        "keyframes or less on average, is read as no track: a detector's ghost that touches "
        "a new partner at every keyframe (None: every track is read).",
    )
    near: float = Field(default=0.6, gt=0)
    level: float = Field(default=0.25, gt=0)
    still: float = Field(default=0.05, gt=0)

    @model_validator(mode="after")
    def _check_vocabularies(self) -> ChainSpec:
        for name, values in (
            ("object_labels", self.object_labels),
            ("relations", self.relations + self.null_relations),
        ):
            if len(set(values)) != len(values):
                raise ValueError(f"{name} holds duplicates: {values}")
        for name, values in (("hand_labels", self.hand_labels), ("tool_labels", self.tool_labels)):
            if unknown := sorted(set(values) - set(self.object_labels)):
                raise ValueError(f"{name} {unknown} are not in object_labels")
        if overlap := sorted(set(self.hand_labels) & set(self.tool_labels)):
            raise ValueError(f"{overlap} are both hand and tool labels")
        rule = self.segment_chain
        if rule is not None and rule.min_handless is not None and not self.hand_labels:
            raise ValueError("segment_chain.min_handless needs hand_labels: which are hands")
        return self

    @property
    def reads_positions(self) -> bool:
        return self.positions


def parse_spec(family: str, data: Any) -> InputSpec | ChainSpec:
    """A manifest's ``input_spec`` as its family's spec; ``ValueError`` when it is not one."""
    if family == "chain":
        return ChainSpec.model_validate(data)
    return InputSpec.model_validate(data)
