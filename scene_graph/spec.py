"""The input spec: everything featurization needs to know about a model.

A spec is stored with every trained model, so that the service builds exactly
the arrays the model was trained on. It is plain data (JSON round-trippable).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class FeaturizationError(ValueError):
    """A scene graph does not fit a model's input spec.

    ``field`` locates the offending value (e.g. ``keyframes[2].nodes[0].label``)
    so that callers can report it; ``allowed`` lists the accepted values when
    the problem is a value outside a vocabulary.
    """

    def __init__(self, field: str, message: str, allowed: list[str] | None = None) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message
        self.allowed = allowed


class InputSpec(BaseModel):
    """How a sequence of keyframes becomes one input graph.

    Node features are the one-hot object class over ``object_labels``, then,
    when ``position_features`` is on, a one-hot of the node's keyframe slot in
    the window, counted so that the newest keyframe is always slot ``W - 1``
    (a short window fills the last slots), then, when ``node_positions`` is on,
    the node's position relative to the mean position of the window's nodes. Edge
    types are numbered: the spatial ``relations`` first (0 … R-1), then, when
    ``temporal_edges`` is on, ``R`` for an edge from a node to the same track in
    the next keyframe and ``R + 1`` for the way back; then, when
    ``relation_changes`` is on, ``<relation>_started`` and ``<relation>_ended``
    for each relation in turn.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    object_labels: list[str] = Field(min_length=1)
    relations: list[str] = Field(min_length=1)
    null_relations: list[str] = Field(
        default_factory=list,
        description="Relations that are accepted but are not edges (e.g. 'no_connection').",
    )
    window: int = Field(ge=1, le=64, description="Keyframes merged into one input graph (W).")
    temporal_edges: bool = True
    symmetric: bool = Field(
        default=True, description="Spatial relations hold both ways: add the reverse edge."
    )
    relation_changes: bool = Field(
        default=False,
        description="Add '<relation>_started' / '_ended' edges where a relation changes.",
    )
    position_features: bool = Field(
        default=False,
        description="Append a one-hot of each node's keyframe slot in the window (W features).",
    )

    node_positions: bool = Field(
        default=False,
        description="Append each node's position [x, y, z], less the mean position of the "
        "window's nodes (3 features); every node must then carry 'position'.",
    )

    @model_validator(mode="after")
    def _check_vocabularies(self) -> InputSpec:
        for name, values in (
            ("object_labels", self.object_labels),
            ("relations", self.relations + self.null_relations),
        ):
            if len(set(values)) != len(values):
                raise ValueError(f"{name} holds duplicates: {values}")
        return self

    @property
    def num_node_features(self) -> int:
        return (
            len(self.object_labels)
            + (self.window if self.position_features else 0)
            + (3 if self.node_positions else 0)
        )

    @property
    def num_edge_types(self) -> int:
        return len(self.edge_type_names)

    @property
    def edge_type_names(self) -> list[str]:
        names = list(self.relations)
        if self.temporal_edges:
            names += ["temporal_next", "temporal_prev"]
        if self.relation_changes:
            names += [f"{r}_{change}" for r in self.relations for change in ("started", "ended")]
        return names
