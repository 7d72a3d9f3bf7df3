"""A replica leaves a whole answer or none: the head goes out in one write with its body.

``gnet serve``'s own HTTP protocol (uvicorn's httptools one, guarded) is fed a
request over a transport that records each write. Before the head was held,
the status line and headers left in a write of their own, and a replica killed
before the body's write (the loop waiting on the GIL is enough) left haproxy a
head with ``Content-Length`` and no body, which it cannot replay: the scale-out
test's killed replica lost one request that way.
"""

from __future__ import annotations

import asyncio
import gc
import weakref
from typing import Any

from uvicorn.config import Config
from uvicorn.server import ServerState

from service.connection_guard import ConnectionLimits, guarded_protocol

LIMITS = ConnectionLimits(
    header_timeout_s=5, max_header_bytes=65536, body_timeout_s=5,
    body_min_bytes_per_s=1, max_connections=100,
)  # fmt: skip


class RecordingTransport(asyncio.Transport):
    """Each ``write`` or ``writelines`` call is one entry: one system call of a socket."""

    def __init__(self) -> None:
        super().__init__()
        self.writes: list[bytes] = []
        self.closed = False

    def write(self, data: bytes | bytearray | memoryview) -> None:
        self.writes.append(bytes(data))

    def writelines(self, list_of_data: Any) -> None:
        self.writes.append(b"".join(bytes(d) for d in list_of_data))

    def close(self) -> None:
        self.closed = True

    def is_closing(self) -> bool:
        return self.closed

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        return {"sockname": ("127.0.0.1", 8000), "peername": ("127.0.0.1", 50000)}.get(
            name, default
        )

    def pause_reading(self) -> None:
        pass

    def resume_reading(self) -> None:
        pass


async def _serve(app: Any, request: bytes, settle_s: float = 0.05) -> RecordingTransport:
    """Feed ``request`` to the guarded protocol running ``app``; what it wrote."""
    config = Config(app, log_config=None, lifespan="off")
    config.load()
    protocol = guarded_protocol(LIMITS)(config=config, server_state=ServerState(), app_state={})  # type: ignore[call-arg]
    transport = RecordingTransport()
    protocol.connection_made(transport)
    protocol.data_received(request)
    await asyncio.sleep(settle_s)
    return transport


def _app(body: bytes, status: int = 200, stall: asyncio.Event | None = None) -> Any:
    async def app(scope: dict[str, Any], receive: Any, send: Any) -> None:
        while (await receive()).get("more_body"):
            pass
        headers = [(b"content-type", b"application/json"), (b"content-length", b"%d" % len(body))]
        await send({"type": "http.response.start", "status": status, "headers": headers})
        if stall is not None:
            await stall.wait()  # the replica dies here, or the loop waits on another thread
        await send({"type": "http.response.body", "body": body})

    return app


GET = b"GET /v1/models HTTP/1.1\r\nHost: gnet\r\n\r\n"


def test_an_answer_leaves_in_one_write() -> None:
    async def scenario() -> None:
        body = b'{"models": ["maniac"]}'
        transport = await _serve(_app(body), GET)
        assert len(transport.writes) == 1, transport.writes
        head, _, sent = transport.writes[0].partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 200 OK") and b"content-length: 22" in head
        assert sent == body

    asyncio.run(asyncio.wait_for(scenario(), 10))


def test_nothing_leaves_before_the_body_so_a_dying_replica_leaves_no_half_answer() -> None:
    async def scenario() -> None:
        stall = asyncio.Event()
        transport = await _serve(_app(b"{}", stall=stall), GET)
        assert transport.writes == []  # killed now, haproxy sees an empty response and replays
        stall.set()
        await asyncio.sleep(0.05)
        assert len(transport.writes) == 1 and transport.writes[0].endswith(b"\r\n\r\n{}")

    asyncio.run(asyncio.wait_for(scenario(), 10))


def test_a_head_request_still_gets_its_head() -> None:
    async def scenario() -> None:
        transport = await _serve(_app(b"{}"), GET.replace(b"GET", b"HEAD"))
        assert len(transport.writes) == 1 and transport.writes[0].startswith(b"HTTP/1.1 200 OK")
        assert transport.writes[0].endswith(b"\r\n\r\n")

    asyncio.run(asyncio.wait_for(scenario(), 10))


def test_continue_goes_out_before_the_body_is_read() -> None:
    async def scenario() -> None:
        request = (
            b"POST /v2/models/maniac/infer HTTP/1.1\r\nHost: gnet\r\nContent-Length: 2\r\n"
            b"Expect: 100-continue\r\n\r\n"
        )
        transport = await _serve(_app(b"{}"), request)
        assert transport.writes == [b"HTTP/1.1 100 Continue\r\n\r\n"]  # the head waits for the body

    asyncio.run(asyncio.wait_for(scenario(), 10))


def test_an_answer_cut_after_its_head_leaves_nothing_so_a_proxy_can_replay_it() -> None:
    async def scenario() -> None:
        async def app(scope: dict[str, Any], receive: Any, send: Any) -> None:
            await receive()
            headers = [(b"content-length", b"10")]
            await send({"type": "http.response.start", "status": 200, "headers": headers})
            raise RuntimeError("the app failed after starting its answer")

        transport = await _serve(app, GET)
        assert transport.closed
        assert transport.writes == []  # not a head that promises 10 bytes: nothing, replayable

    asyncio.run(asyncio.wait_for(scenario(), 10))


def test_a_request_cycle_is_freed_with_its_answer_not_left_to_the_collector() -> None:
    """The held head's writer once held its request cycle (a reference cycle), so every
    request's cycle, scope and body waited for the cyclic garbage collector."""

    async def scenario() -> None:
        config = Config(_app(b"{}"), log_config=None, lifespan="off")
        config.load()
        protocol = guarded_protocol(LIMITS)(config=config, server_state=ServerState(), app_state={})  # type: ignore[call-arg]
        transport = RecordingTransport()
        protocol.connection_made(transport)
        protocol.data_received(GET)
        await asyncio.sleep(0.05)
        first = weakref.ref(protocol.cycle)  # type: ignore[attr-defined]
        protocol.data_received(GET)  # keep-alive: the next request takes the connection
        await asyncio.sleep(0.05)
        assert len(transport.writes) == 2
        assert first() is None  # freed by its last reference: the collector is off

    enabled = gc.isenabled()
    gc.disable()
    try:
        asyncio.run(asyncio.wait_for(scenario(), 10))
    finally:
        if enabled:
            gc.enable()
