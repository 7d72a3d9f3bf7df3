"""``POST /v1/models/{name}/echo``: the predict route without the model, for benchmarks.

Mounted only when ``GNET_BENCH_ECHO=true`` (404 otherwise) and left out of the
OpenAPI schema. It takes the very body ``/predict`` takes, parsed and
validated by the same schema, resolves the model and checks the same limits,
then answers without featurizing or running anything: the HTTP stack's own
ceiling, against which ``benchmarks/http_load.py`` measures ``/predict``.
"""

from __future__ import annotations

from fastapi import APIRouter

from service.bodies import SequenceBody
from service.dataplane.entry import EchoResponse
from service.deps import ModelDep, StateDep

router = APIRouter(prefix="/v1/models", tags=["benchmark"], include_in_schema=False)


@router.post("/{name}/echo")
async def echo(model: ModelDep, state: StateDep, body: SequenceBody) -> EchoResponse:
    return await state.dataplane.echo(model, body)
