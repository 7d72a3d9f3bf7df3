"""A sequence step's answer as every transport sends it (REST, the WebSocket, the direct
path): the engine's :class:`~service.sequences.steps.StepAnswer` as a
:class:`~service.schemas.StepResponse`."""

from __future__ import annotations

from service.schemas import StepResponse, answer_fields
from service.sequences.steps import StepAnswer


def step_response(answer: StepAnswer) -> StepResponse:
    model = answer.model
    heads = answer_fields(model.classes, answer.probabilities)
    return StepResponse(
        model=model.name,
        version=model.version,
        sequence_id=answer.sequence_id,
        step=answer.step,
        state=answer.token,
        ended=answer.ended,
        **heads,
    )
