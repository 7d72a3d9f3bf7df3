"""The v2 gRPC server: ``inference.GRPCInferenceService`` over the shared engine.

ServerLive, ServerReady, ModelReady, ServerMetadata, ModelMetadata,
ModelInfer and the bidirectional ModelStreamInfer, with Triton's sequence
parameters (``sequence_id``, ``sequence_start``, ``sequence_end``): a request
naming a sequence is one step of it (its inputs the newest window, the
server keeping the state), exactly as ``POST /v2/models/{name}/infer``. The
handlers are registered by hand (a generic handler over the generated
messages), so nothing depends on generated service stubs.

Every call, and every message of a stream, gets a request id (the
``x-request-id`` metadata if sane, else a fresh one, sent back as trailing
metadata of a unary call, with its status, and as initial metadata of a
stream), a JSON access line and ``gnet_stream_messages_total`` /
``gnet_stream_message_duration_seconds`` with ``transport="grpc"``. A
failure aborts a unary call with the status of :func:`convert.status_of`;
on a stream it is sent as that message's ``error_message`` and the stream
stays open, as Triton does.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import grpc
from google.protobuf.message import DecodeError
from grpc import aio

from scene_graph import FeaturizationError
from service import v2
from service.assembly import Service
from service.dataplane.admission import cost_of_bytes
from service.dataplane.callers import KEY_HEADER
from service.failures import InvalidInput, ServiceError
from service.grpc import grpc_predict_v2_pb2 as pb
from service.grpc.convert import infer_request, infer_response, status_of
from service.logs import request_id_from, reset_request_id, set_request_id
from service.runtime import LoadedModel

SERVICE_NAME = "inference.GRPCInferenceService"
access_log = logging.getLogger("gnet.access")


def peer_host(peer: str | None) -> str | None:
    """``ipv4:127.0.0.1:5000`` / ``ipv6:[::1]:5000`` → the address, as REST names a peer."""
    if not peer:
        return None
    _, _, address = peer.partition(":")
    host = address.rsplit(":", 1)[0] if address.count(":") >= 1 else address
    return host.strip("[]") or None


def caller_of(service: Service, context: aio.ServicerContext) -> str:
    """The caller, from the ``x-api-key`` metadata or the peer address (as over REST)."""
    sent = [
        value
        for key, value in context.invocation_metadata() or ()
        if key == KEY_HEADER and isinstance(value, str)
    ]
    return service.callers.identify(sent, peer_host(context.peer()))


def _version(text: str) -> int | None:
    if not text:
        return None
    if not text.isdigit() or not 1 <= int(text) <= 2**31 - 1:
        raise InvalidInput(f"model_version {text[:40]!r} is not a version number", field="version")
    return int(text)


class InferenceServicer:
    """The protocol's methods; each returns its response or raises a failure."""

    def __init__(self, service: Service) -> None:
        self.service = service

    async def server_live(self, request: pb.ServerLiveRequest) -> pb.ServerLiveResponse:
        return pb.ServerLiveResponse(live=True)

    async def server_ready(self, request: pb.ServerReadyRequest) -> pb.ServerReadyResponse:
        return pb.ServerReadyResponse(ready=self.service.registry.ready)

    async def model_ready(
        self, request: pb.ModelReadyRequest, context: aio.ServicerContext
    ) -> pb.ModelReadyResponse:
        if request.version:  # naming a version may load it: only for a known caller
            caller_of(self.service, context)
        await self.service.registry.get(request.name, _version(request.version))
        return pb.ModelReadyResponse(ready=True)

    async def server_metadata(self, request: pb.ServerMetadataRequest) -> pb.ServerMetadataResponse:
        meta = v2.server_metadata()
        return pb.ServerMetadataResponse(
            name=meta.name, version=meta.version, extensions=meta.extensions
        )

    async def model_metadata(
        self, request: pb.ModelMetadataRequest, context: aio.ServicerContext
    ) -> pb.ModelMetadataResponse:
        if request.version:
            caller_of(self.service, context)
        registry = self.service.registry
        model = await registry.get(request.name, _version(request.version))
        versions = registry.served(request.name).versions if not request.version else []
        meta = v2.model_metadata(request.name, model.manifest, versions or [model.version])
        response = pb.ModelMetadataResponse(
            name=meta.name, versions=meta.versions, platform=meta.platform
        )
        for tensor in meta.inputs:
            response.inputs.add(name=tensor.name, datatype=tensor.datatype, shape=tensor.shape)
        for tensor in meta.outputs:
            response.outputs.add(name=tensor.name, datatype=tensor.datatype, shape=tensor.shape)
        return response

    async def model_infer(
        self, request: pb.ModelInferRequest, note: Callable[[LoadedModel], None], caller: str
    ) -> pb.ModelInferResponse:
        service = self.service
        size = request.ByteSize()
        wait = service.callers.bytes_wait(caller, size)
        if wait > 0:  # over its byte rate: it waits on itself, as over REST
            await asyncio.sleep(wait)
        version = _version(request.model_version)
        # Admitted (a place, and its turn by cost) before the model is resolved or loaded,
        # as over REST.
        async with service.admission.admit(caller, cost_of_bytes(size)):
            model = await service.registry.get(request.model_name, version)
            parsed, tail = infer_request(request)
            answer = await v2.infer(service, model, version, parsed, tail, caller)
        note(answer.model)
        return infer_response(
            answer.model.name,
            answer.model.version,
            parsed.id,
            answer.arrays,
            {k: str(v) for k, v in (answer.parameters or {}).items()},
        )


class _Call:
    """The request id, access line and metrics of one call or stream message."""

    def __init__(self, service: Service, method: str, context: aio.ServicerContext) -> None:
        self.metrics, self.method = service.metrics, method
        sent = dict(context.invocation_metadata() or ()).get("x-request-id")
        self.request_id = request_id_from(sent if isinstance(sent, str) else None)
        self.model: LoadedModel | None = None

    def note(self, model: LoadedModel) -> None:
        self.model = model

    async def run(self, work: Callable[[], Awaitable[Any]]) -> tuple[Any, Exception | None]:
        token = set_request_id(self.request_id)
        started, outcome = time.perf_counter(), "ok"
        result: Any = None
        failure: Exception | None = None
        try:
            result = await work()
        except (ServiceError, FeaturizationError) as error:  # the client's; else a bug
            failure = error
        except Exception as error:
            access_log.error("unhandled error in gRPC %s", self.method, exc_info=error)
            failure = error
        try:
            code = grpc.StatusCode.OK
            if failure is not None:
                code, _, outcome = status_of(failure)
            seconds = time.perf_counter() - started
            model = self.model
            labels = (model.name, str(model.version)) if model else ("", "")
            self.metrics.messages.labels("grpc", self.method, *labels, outcome).inc()
            self.metrics.message_latency.labels("grpc", self.method).observe(seconds)
            access_log.info(
                "GRPC %s %s",
                self.method,
                code.name,
                extra={
                    "fields": {
                        "method": "GRPC",
                        "route": f"/{SERVICE_NAME}/{self.method}",
                        "status": code.name,
                        "duration_ms": round(1000 * seconds, 3),
                        "model": labels[0] or None,
                        "version": labels[1] or None,
                    }
                },
            )
        finally:
            reset_request_id(token)
        return result, failure


def parse(message_type: Any, raw: bytes) -> Any:
    try:
        return message_type.FromString(raw)
    except DecodeError as error:
        raise InvalidInput(
            f"malformed protobuf {message_type.__name__}: {error}", field="request"
        ) from error


def _infer_with(
    servicer: InferenceServicer, raw: bytes, call: _Call, caller: str
) -> Callable[[], Awaitable[pb.ModelInferResponse]]:
    return lambda: servicer.model_infer(parse(pb.ModelInferRequest, raw), call.note, caller)


def _handlers(service: Service) -> grpc.GenericRpcHandler:
    servicer = InferenceServicer(service)

    def unary(method: str, function: Any, request_type: Any, response_type: Any) -> Any:
        async def handle(raw: bytes, context: aio.ServicerContext) -> Any:
            call = _Call(service, method, context)
            # With the status, not as initial metadata: sending that first is an operation
            # of its own, ~10 % of a small call's time (v2 gRPC at c=8, benchmarks.grpc_ab).
            request_id = (("x-request-id", call.request_id),)
            context.set_trailing_metadata(request_id)

            async def work() -> Any:
                request = parse(request_type, raw)
                if method == "ModelInfer":
                    return await function(request, call.note, caller_of(service, context))
                if method in ("ModelReady", "ModelMetadata"):
                    return await function(request, context)
                return await function(request)

            result, failure = await call.run(work)
            if failure is not None:
                code, message, _ = status_of(failure)
                await context.abort(code, message, request_id)
            return result

        # Bytes in, parsed in the handler: grpcio answers a request it cannot
        # deserialize with a bare INTERNAL; this says INVALID_ARGUMENT and why.
        return grpc.unary_unary_rpc_method_handler(
            handle, response_serializer=response_type.SerializeToString
        )

    async def stream(
        requests: AsyncIterator[bytes], context: aio.ServicerContext
    ) -> AsyncIterator[pb.ModelStreamInferResponse]:
        await context.send_initial_metadata(
            (("x-request-id", _Call(service, "ModelStreamInfer", context).request_id),)
        )
        with contextlib.ExitStack() as held:
            try:
                caller = caller_of(service, context)
                held.enter_context(service.callers.grpc_stream(caller))  # one of its places
            except ServiceError as error:
                code, message, _ = status_of(error)
                await context.abort(code, message)
            async for raw in requests:
                call = _Call(service, "ModelStreamInfer", context)
                result, failure = await call.run(_infer_with(servicer, raw, call, caller))
                if failure is not None:
                    yield pb.ModelStreamInferResponse(error_message=status_of(failure)[1])
                else:
                    yield pb.ModelStreamInferResponse(infer_response=result)

    methods = {
        "ServerLive": unary(
            "ServerLive", servicer.server_live, pb.ServerLiveRequest, pb.ServerLiveResponse
        ),
        "ServerReady": unary(
            "ServerReady", servicer.server_ready, pb.ServerReadyRequest, pb.ServerReadyResponse
        ),
        "ModelReady": unary(
            "ModelReady", servicer.model_ready, pb.ModelReadyRequest, pb.ModelReadyResponse
        ),
        "ServerMetadata": unary(
            "ServerMetadata",
            servicer.server_metadata,
            pb.ServerMetadataRequest,
            pb.ServerMetadataResponse,
        ),
        "ModelMetadata": unary(
            "ModelMetadata",
            servicer.model_metadata,
            pb.ModelMetadataRequest,
            pb.ModelMetadataResponse,
        ),
        "ModelInfer": unary(
            "ModelInfer", servicer.model_infer, pb.ModelInferRequest, pb.ModelInferResponse
        ),
        "ModelStreamInfer": grpc.stream_stream_rpc_method_handler(
            stream,
            response_serializer=pb.ModelStreamInferResponse.SerializeToString,
        ),
    }
    return grpc.method_handlers_generic_handler(SERVICE_NAME, methods)


def grpc_server(service: Service, host: str, port: int) -> tuple[aio.Server, int]:
    """A bound (not yet started) server and its port; ``OSError`` if it cannot bind."""
    limit = service.settings.max_body_bytes
    server = aio.server(
        options=[
            ("grpc.max_receive_message_length", limit),
            ("grpc.max_send_message_length", 64 << 20),
        ]
    )
    server.add_generic_rpc_handlers((_handlers(service),))
    try:
        bound = server.add_insecure_port(f"{host}:{port}")
    except RuntimeError as error:
        raise OSError(str(error)) from error
    if bound == 0:
        raise OSError(f"cannot listen on {host}:{port}")
    return server, bound
