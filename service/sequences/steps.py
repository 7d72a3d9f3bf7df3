"""What a step is made of: the sequence id, the answer, and the state kept between steps."""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np

from scene_graph import FeaturizationError, InputSpec, Keyframe
from scene_graph.chain_spec import ChainSpec
from service.failures import InvalidInput
from service.predictors import SequenceState
from service.runtime import LoadedModel

SEQUENCE_ID = re.compile(r"[A-Za-z0-9._:-]{1,128}")


def check_sequence_id(sequence_id: str) -> str:
    if not SEQUENCE_ID.fullmatch(sequence_id):
        shown = (
            sequence_id
            if len(sequence_id) <= 40
            else f"{sequence_id[:40]}… ({len(sequence_id)} chars)"
        )
        raise InvalidInput(
            f"sequence id {shown!r} must be 1–128 characters of A-Z a-z 0-9 . _ : -",
            field="sequence_id",
        )
    return sequence_id


@dataclass(frozen=True)
class StepAnswer:
    """The answer for the newest keyframe of a step."""

    model: LoadedModel
    sequence_id: str
    step: int
    """Keyframes of this sequence read so far, this one included."""
    probabilities: dict[str, np.ndarray]
    """Head → [C]."""
    state: SequenceState
    token: str
    ended: bool


def compact(state: SequenceState, spec: InputSpec | ChainSpec) -> SequenceState:
    """``state`` without the edges of null relations (MANIAC's ``no_connection``: 50 of a
    keyframe's 55 edges), which featurization skips first of all — so the next windows
    are the same arrays, while what a live sequence holds and its token shrink ~8×."""
    null = set(spec.null_relations)
    if not null or not any(e.relation in null for k in state.keyframes for e in k.edges):
        return state
    kept = tuple(
        Keyframe.model_construct(
            nodes=k.nodes, edges=[e for e in k.edges if e.relation not in null]
        )
        for k in state.keyframes
    )
    return dataclasses.replace(state, keyframes=kept)


def ended(answer: StepAnswer) -> StepAnswer:
    return StepAnswer(
        answer.model,
        answer.sequence_id,
        answer.step,
        answer.probabilities,
        answer.state,
        answer.token,
        True,
    )


def keyframe_error(error: Exception, index: int) -> Exception:
    """A featurization error in keyframe ``index`` of the request names it so (the
    predictor counts keyframes from the sequence's start)."""
    if isinstance(error, FeaturizationError) and error.field.startswith("keyframes["):
        rest = error.field.split("]", 1)[1]
        return FeaturizationError(f"keyframes[{index}]{rest}", error.message, error.allowed)
    return error


# Measured with tracemalloc on parsed keyframes: ~490 bytes per node or edge object
# (the pydantic model, its dict and its strings); rounded up so the estimate errs high.
BYTES_PER_ELEMENT = 512
BYTES_PER_SEQUENCE = 2048  # the table entry, its lock, the answer it keeps


def state_bytes(state: SequenceState) -> int:
    """What a live sequence holding ``state`` costs the process, estimated."""
    elements = sum(len(k.nodes) + len(k.edges) for k in state.keyframes)
    tensor = state.tensor.nbytes if state.tensor is not None else 0
    return BYTES_PER_SEQUENCE + BYTES_PER_ELEMENT * elements + tensor
