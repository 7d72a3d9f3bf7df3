"""A sequence step's answer as every transport sends it (REST, the WebSocket, the direct
path): the engine's :class:`~service.sequences.steps.StepAnswer` as a
:class:`~service.schemas.StepResponse`; and one REST step, which the FastAPI route and
the direct path (``service/http_direct.py``) both answer with."""

from __future__ import annotations

from typing import TYPE_CHECKING

from service.dataplane.recording import note_model
from service.schemas import StepRequest, StepResponse, answer_fields
from service.sequences.steps import StepAnswer

if TYPE_CHECKING:
    from service.assembly import Service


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


async def rest_step(
    service: Service,
    name: str,
    sequence_id: str,
    body: StepRequest,
    version: int | None,
    alias: str | None,
    caller: str,
) -> StepResponse:
    """One ``POST /v1/models/{name}/sequences/{sequence_id}``, its body parsed and its
    model known to be served: the keyframe limits, then the step through the engine."""
    service.limits.keyframes(body.keyframes)
    answer = await service.sequences.step(
        name,
        sequence_id,
        body.keyframes,
        start=body.start,
        end=body.end,
        token=body.state,
        version=version,
        alias=alias,
        caller=caller,
    )
    note_model(answer.model.name, answer.model.version)
    return step_response(answer)
