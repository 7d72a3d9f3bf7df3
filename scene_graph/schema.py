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


class Node(BaseModel):
    """One tracked object in a keyframe."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: TrackId = Field(description="Track id, stable across the keyframes of a sequence.")
    label: Label = Field(description="Object class, e.g. 'Hand' or 'Knife'.")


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


class Sequence(BaseModel):
    """Consecutive keyframes of one scene, oldest first."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    keyframes: list[Keyframe] = Field(min_length=1)
