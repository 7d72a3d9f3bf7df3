"""Request and response bodies of the ``/v1`` API, and how results fill them.

Requests reuse the contract's own :class:`scene_graph.Sequence`, so the
service accepts exactly what ``gnet export-demo`` writes and what training
featurizes; nothing here re-describes a scene graph.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from model_store import Manifest
from scene_graph import InputSpec, Keyframe, Sequence
from scene_graph.chain_spec import ChainSpec, parse_spec
from scene_graph.contract import SEGMENT_OUTPUT
from scene_graph.segment_chain import chain_featurizer
from service.runtime import LoadedModel


class HeadResult(BaseModel):
    label: str = Field(
        description="The most probable class (the recognition head of a model answering in "
        "segments: the current segment's action)."
    )
    probabilities: dict[str, float] = Field(
        description="Class name → probability (sums to 1), of the newest keyframe alone."
    )


class EndedSegment(BaseModel):
    action: str
    start: int = Field(description="Its first keyframe (0: the sequence's first).")
    end: int = Field(description="Its last keyframe.")


class SegmentResult(BaseModel):
    """Where the answer's segment began, and the segment before it once one has ended."""

    action: str = Field(description="The current segment's action (= recognition.label).")
    since: int = Field(description="The keyframe it began at (0: the sequence's first).")
    ended: EndedSegment | None = Field(
        description="The segment that ended last; null while the first one lasts."
    )


SEGMENT_DESCRIPTION = (
    "The answer in segments (a model whose spec has `segments`; null for others): the "
    "current action since which keyframe, and which action ended where."
)


class Prediction(BaseModel):
    keyframes: int = Field(description="Keyframes read: the answer is for the last of them.")
    recognition: HeadResult = Field(description="The action happening in the window.")
    prediction: HeadResult | None = Field(
        default=None, description="The next action; null for a recognition-only model."
    )
    segment: SegmentResult | None = Field(default=None, description=SEGMENT_DESCRIPTION)


class PredictResponse(BaseModel):
    model: str
    version: int = Field(description="The version that produced this answer.")
    keyframes: int = Field(description="Keyframes read: the answer is for the last of them.")
    recognition: HeadResult = Field(description="The action happening in the window.")
    prediction: HeadResult | None = Field(
        default=None, description="The next action; null for a recognition-only model."
    )
    segment: SegmentResult | None = Field(default=None, description=SEGMENT_DESCRIPTION)


class BatchRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    instances: list[Sequence] = Field(min_length=1, description="Sequences, each as /predict.")


class BatchResponse(BaseModel):
    model: str
    version: int
    results: list[Prediction] = Field(description="One result per instance, in order.")


class EmbedResponse(BaseModel):
    model: str
    version: int
    embedding: list[float] = Field(description="Mean of the encoder's μ over the window's nodes.")


class InputSpecInfo(BaseModel):
    """What a client may send, and what of it the model reads."""

    object_labels: list[str]
    relations: list[str]
    null_relations: list[str]
    reads: list[str] = Field(
        description="The parts of a keyframe the model reads: node 'label', node 'id' "
        "(tracks), edge 'relation', and node 'position' where the model uses positions."
    )
    window: int | None = Field(
        default=None, description="Keyframes merged into one input graph (W); None for chain."
    )
    temporal_edges: bool | None = None
    symmetric: bool | None = None
    position_features: bool | None = None
    num_node_features: int | None = Field(
        default=None, description="F, the width of the v2 input x (graph families)."
    )
    edge_types: list[str] | None = Field(
        default=None, description="Names of edge_type values 0, 1, … (v2, graph families)."
    )
    num_features: int | None = Field(
        default=None, description="F, the width of the v2 input features (family chain)."
    )

    @classmethod
    def of(cls, spec: InputSpec | ChainSpec) -> InputSpecInfo:
        common = {
            "object_labels": spec.object_labels,
            "relations": spec.relations,
            "null_relations": spec.null_relations,
        }
        if isinstance(spec, ChainSpec):
            reads = ["id", "label", "relation"] + (["position"] if spec.positions else [])
            return cls(**common, reads=reads, num_features=chain_featurizer(spec).num_features)
        reads = ["id", "label", "relation"] + (["position"] if spec.node_positions else [])
        return cls(
            **common,
            reads=reads,
            window=spec.window,
            temporal_edges=spec.temporal_edges,
            symmetric=spec.symmetric,
            position_features=spec.position_features,
            num_node_features=spec.num_node_features,
            edge_types=spec.edge_type_names,
        )


class VersionInfo(BaseModel):
    version: int
    family: str = Field(
        description="gnet (windowed, the paper's), temporal (a sequence model) or chain "
        "(the event-chain model)."
    )
    created_at: datetime
    git_commit: str | None
    aliases: list[str]
    loaded: bool = Field(description="Held in memory now.")
    metrics: dict[str, Any]
    input_spec: InputSpecInfo | None
    classes: dict[str, list[str]]


class ModelInfo(BaseModel):
    name: str
    ready: bool = Field(description="A default version is loaded and warm.")
    serving: int | None = Field(description="The version answering when none is asked for.")
    aliases: dict[str, int]
    versions: list[VersionInfo]
    input_spec: InputSpecInfo | None = Field(description="Of the serving version.")
    classes: dict[str, list[str]] | None = Field(description="Of the serving version, per head.")
    problem: str | None = Field(
        default=None,
        description="Why the model is served degraded, e.g. its aliases.json cannot be "
        "read (the aliases last read are kept; none: the latest verified version serves).",
    )


class ModelList(BaseModel):
    models: list[ModelInfo]


class AliasHistoryEntry(BaseModel):
    time: datetime
    alias: str
    from_: int | None = Field(alias="from", description="The version before (null: unset).")
    to: int | None = Field(description="The version after (null: removed).")
    who: str | None = Field(
        description="Who made the change (a host name): shown to the admin token only."
    )

    model_config = ConfigDict(populate_by_name=True)


class AliasHistory(BaseModel):
    model: str
    total: int = Field(description="Alias changes ever made.")
    offset: int = Field(description="Index of the first change on this page (0: the oldest).")
    changes: list[AliasHistoryEntry] = Field(description="This page of changes, oldest first.")


class AliasUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    version: int = Field(ge=1, le=2**31 - 1)


class AliasChanged(BaseModel):
    model: str
    alias: str
    version: int
    previous: int | None
    serving: int | None = Field(description="The default version once the change was applied.")


def finite(value: Any) -> Any:
    """JSON has no NaN: non-finite floats in free-form metrics become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def spec_info(manifest: Manifest) -> InputSpecInfo | None:
    try:
        return InputSpecInfo.of(parse_spec(manifest.family, manifest.input_spec))
    except ValueError:
        return None


def head_result(classes: list[str], probabilities: np.ndarray) -> HeadResult:
    values = [float(p) for p in probabilities]
    return HeadResult(
        label=classes[int(np.argmax(probabilities))],
        probabilities=dict(zip(classes, values, strict=True)),
    )


def answer_fields(classes: dict[str, list[str]], answer: dict[str, np.ndarray]) -> dict[str, Any]:
    """One answer's heads (``answer``: head → [C], and a segment model's
    :data:`SEGMENT_OUTPUT` → [5]) as the fields of a prediction or a step."""
    fields: dict[str, Any] = {
        h: head_result(classes[h], p) for h, p in answer.items() if h != SEGMENT_OUTPUT
    }
    columns = answer.get(SEGMENT_OUTPUT)
    if columns is not None:
        names = classes["recognition"]
        action, since, ended, start, end = (int(c) for c in columns)
        fields["recognition"].label = names[action]
        fields["segment"] = SegmentResult(
            action=names[action],
            since=since,
            ended=EndedSegment(action=names[ended], start=start, end=end) if ended >= 0 else None,
        )
    return fields


def predictions(
    model: LoadedModel, probabilities: dict[str, np.ndarray], sequences: list[Sequence]
) -> list[Prediction]:
    """One :class:`Prediction` per sequence of a batch."""
    return [
        Prediction(
            keyframes=len(sequence.keyframes),
            **answer_fields(model.classes, {h: p[i] for h, p in probabilities.items()}),
        )
        for i, sequence in enumerate(sequences)
    ]


class StepRequest(BaseModel):
    """One step of a sequence: its newest keyframe(s), and whether it starts or ends here."""

    model_config = ConfigDict(extra="forbid")

    keyframes: list[Keyframe] = Field(
        min_length=1, description="The new keyframe(s), oldest first; the answer is for the last."
    )
    start: bool = Field(
        default=False, description="Begin the sequence (again): from `state` if given."
    )
    end: bool = Field(default=False, description="End the sequence after these keyframes.")
    state: str | None = Field(
        default=None,
        max_length=1 << 20,
        description="A state token from an earlier answer: with `start`, resume exactly there "
        "(on any replica sharing GNET_SEQUENCE_KEY).",
    )


class StepResponse(BaseModel):
    model: str
    version: int = Field(description="The version the sequence is pinned to.")
    sequence_id: str
    step: int = Field(description="Keyframes of the sequence read so far, this one included.")
    recognition: HeadResult
    prediction: HeadResult | None = None
    segment: SegmentResult | None = Field(default=None, description=SEGMENT_DESCRIPTION)
    state: str = Field(description="Opaque, signed state token: resume from here.")
    ended: bool = False


class SequenceEnded(BaseModel):
    model: str
    version: int
    sequence_id: str
    step: int = Field(description="Keyframes the sequence read.")
    ended: bool = True
