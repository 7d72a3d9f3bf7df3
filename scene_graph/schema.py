"""Pydantic schema of a scene graph: one keyframe, and a sequence of them.

A node's ``id`` is a track id: the same physical object keeps its id across the
keyframes of a sequence, which is what temporal edges are built from. The
schema checks what can be checked without a model (ids unique, edges between
existing nodes); the object and relation vocabularies belong to a model and are
checked against its :class:`~scene_graph.spec.InputSpec` during featurization.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator
from pydantic.dataclasses import dataclass

Label = Annotated[str, Field(min_length=1, max_length=64)]
TrackId = Annotated[int, Field(ge=0, le=2**31 - 1)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


# A keyframe's nodes and edges are most of what a request holds (a large body: tens of
# thousands), so they are slotted dataclasses rather than models: validated the same,
# each one object instead of three (a model, its __dict__ and its fields-set), which
# parses a 1,000-edge keyframe in about 0.6 of the time and gives the collector a third
# of the objects to track. Change one with ``dataclasses.replace``.
_ITEM = ConfigDict(extra="forbid")


@dataclass(frozen=True, slots=True, config=_ITEM)
class Node:
    """One tracked object in a keyframe."""

    id: TrackId = Field(description="Track id, stable across the keyframes of a sequence.")
    label: Label = Field(description="Object class, e.g. 'Hand' or 'Knife'.")
    position: tuple[FiniteFloat, FiniteFloat, FiniteFloat] | None = Field(
        default=None,
        description="The object's 3D position [x, y, z] (MANIAC: the segment's centre, "
        "camera frame, metres); required by models whose input spec has node_positions.",
    )


@dataclass(frozen=True, slots=True, config=_ITEM)
class Edge:
    """A spatial relation between two nodes of the same keyframe."""

    source: TrackId
    target: TrackId
    relation: Label = Field(description="Relation name, e.g. 'touching'.")


class Keyframe(BaseModel):
    """The scene graph of one keyframe."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    nodes: list[Node] = Field(default_factory=list)
    edges: list[Edge] = Field(default_factory=list)

    @model_validator(mode="after")
    def _check_references(self) -> Keyframe:
        ids = [node.id for node in self.nodes]
        seen: set[int] = set()
        for node_id in ids:
            if node_id in seen:
                raise ValueError(f"duplicate node id {node_id}")
            seen.add(node_id)
        for index, edge in enumerate(self.edges):
            for end in ("source", "target"):
                node_id = getattr(edge, end)
                if node_id not in seen:
                    raise ValueError(
                        f"edges[{index}].{end} = {node_id} names no node of this keyframe"
                    )
            if edge.source == edge.target:
                raise ValueError(f"edges[{index}] is a self-loop on node {edge.source}")
        return self


class Segment(BaseModel):
    """One action of a recording that shows several: keyframes ``start`` to ``end - 1``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    action: Label = Field(description="The action these keyframes show, e.g. 'cutting'.")
    start: Annotated[int, Field(ge=0)] = Field(description="Its first keyframe's index.")
    end: Annotated[int, Field(ge=1)] = Field(description="One past its last keyframe's index.")

    @model_validator(mode="after")
    def _not_empty(self) -> Segment:
        if self.end <= self.start:
            raise ValueError(f"end {self.end} is not after start {self.start}")
        return self


class Source(BaseModel):
    """Where a recorded sequence comes from: what ``gnet export-demo`` notes beside it.

    Never featurized, so a model answers the same with or without it; it lets a
    viewer (the service's ``/demo`` page) name the true action and show the
    recorded image of each keyframe.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    dataset: Label = Field(description="e.g. 'maniac'.")
    demo: Label = Field(description="The recording's name, e.g. 'Chopping_14'.")
    split: Label | None = Field(default=None, description="'training', 'validation' or 'test'.")
    action: Label | None = Field(default=None, description="The action shown, e.g. 'chopping'.")
    group: Label | None = Field(
        default=None,
        description="Who or when it was recorded (a subject, a day): `gnet cv` holds each "
        "group out in turn when every sequence of a dataset names one.",
    )
    keyframe_ids: list[Annotated[int, Field(ge=0, le=2**31 - 1)]] | None = Field(
        default=None, description="The recording's id of each keyframe, in order."
    )
    segments: list[Segment] | None = Field(
        default=None,
        min_length=1,
        description="A recording of several actions: the action of every keyframe, as "
        "segments in order that cover every keyframe once (end exclusive).",
    )

    def keyframe_actions(self, num_keyframes: int) -> list[str] | None:
        """The action of each keyframe (from ``segments``, else ``action``), or None."""
        if self.segments is not None:
            return [s.action for s in self.segments for _ in range(s.start, s.end)]
        return None if self.action is None else [self.action] * num_keyframes


class Sequence(BaseModel):
    """Consecutive keyframes of one scene, oldest first."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    keyframes: list[Keyframe] = Field(min_length=1)
    source: Source | None = Field(
        default=None, description="Optional provenance (ignored by the models)."
    )

    @model_validator(mode="after")
    def _one_id_per_keyframe(self) -> Sequence:
        ids = self.source.keyframe_ids if self.source else None
        if ids is not None and len(ids) != len(self.keyframes):
            raise ValueError(
                f"source.keyframe_ids has {len(ids)} ids for {len(self.keyframes)} keyframes"
            )
        if self.source is not None and self.source.segments is not None:
            _check_segments(self.source, len(self.keyframes))
        return self


def _check_segments(source: Source, num_keyframes: int) -> None:
    """Segments in order, without gap or overlap, covering keyframes 0 … T-1."""
    segments = source.segments or []
    expected = 0
    for index, segment in enumerate(segments):
        where = f"source.segments[{index}]"
        if segment.start != expected:
            what = "a gap" if segment.start > expected else "an overlap"
            raise ValueError(
                f"{where}.start = {segment.start}: expected {expected} ({what}; segments must "
                "cover every keyframe once, in order)"
            )
        if segment.end > num_keyframes:
            raise ValueError(
                f"{where}.end = {segment.end}: past the last keyframe (the sequence has "
                f"{num_keyframes})"
            )
        expected = segment.end
    if expected != num_keyframes:
        raise ValueError(
            f"source.segments[{len(segments) - 1}].end = {expected}: keyframes {expected} to "
            f"{num_keyframes - 1} have no segment"
        )
    actions = {s.action for s in segments}
    if source.action is not None and source.action not in actions:
        raise ValueError(
            f"source.action = {source.action!r}: not the action of any of source.segments "
            f"{sorted(actions)}"
        )
