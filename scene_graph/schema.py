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

Label = Annotated[str, Field(min_length=1, max_length=64)]
TrackId = Annotated[int, Field(ge=0, le=2**31 - 1)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class Node(BaseModel):
    """One tracked object in a keyframe."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: TrackId = Field(description="Track id, stable across the keyframes of a sequence.")
    label: Label = Field(description="Object class, e.g. 'Hand' or 'Knife'.")
    position: tuple[FiniteFloat, FiniteFloat, FiniteFloat] | None = Field(
        default=None,
        description="The object's 3D position [x, y, z] (MANIAC: the segment's centre, "
        "camera frame, metres); required by models whose input spec has node_positions.",
    )


class Edge(BaseModel):
    """A spatial relation between two nodes of the same keyframe."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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
        return self
