"""The asyncio client: httpx's AsyncClient for REST, ``websockets``' asyncio client."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator, Iterable
from typing import Any

import httpx
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

from gnet_client._answers import Answer, as_json
from gnet_client._errors import ServiceError, StreamClosed
from gnet_client._sync import reply_of, stream_url


class AsyncClient:
    """:class:`gnet_client.Client` over asyncio."""

    def __init__(self, url: str, *, timeout: float = 30.0, retries: int = 3) -> None:
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.retries = retries
        self._http = httpx.AsyncClient(base_url=self.url, timeout=timeout)

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def predict(
        self, sequence: Any, model: str, *, version: int | None = None, alias: str | None = None
    ) -> Answer:
        params = {k: v for k, v in (("version", version), ("alias", alias)) if v is not None}
        response = await self._http.post(
            f"/v1/models/{model}/predict", json=as_json(sequence), params=params
        )
        if response.status_code != 200:
            raise ServiceError(response.json(), response.status_code)
        return Answer.of(response.json())

    def stream(
        self, model: str, *, version: int | None = None, alias: str | None = None
    ) -> AsyncStream:
        return AsyncStream(stream_url(self.url, model, version, alias), self.timeout, self.retries)


class AsyncStream:
    """:class:`gnet_client.Stream` over asyncio (``async with``, ``async for``)."""

    def __init__(self, url: str, timeout: float, retries: int) -> None:
        self.url, self.timeout, self.retries = url, timeout, retries
        self.state: str | None = None
        self.resumes = 0
        self._ws: ClientConnection | None = None
        self._closed = False

    async def __aenter__(self) -> AsyncStream:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def feed(self, keyframes: Iterable[Any]) -> AsyncIterator[Answer]:
        for keyframe in keyframes:
            yield await self.send(keyframe)

    async def _connection(self) -> ClientConnection:
        if self._closed:
            raise StreamClosed("the stream is closed")
        if self._ws is None:
            self._ws = await connect(self.url, open_timeout=self.timeout)
            if self.state is not None:
                await self._resume(self._ws)
        return self._ws

    async def _resume(self, ws: ClientConnection) -> None:
        await ws.send(json.dumps({"control": "resume", "state": self.state}))
        reply = reply_of(await asyncio.wait_for(ws.recv(), self.timeout))
        if "error" in reply:
            raise ServiceError(reply)
        self.resumes += 1

    async def send(self, keyframe: Any) -> Answer:
        message = json.dumps(as_json(keyframe))
        for attempt in range(self.retries + 1):
            try:
                ws = await self._connection()
                await ws.send(message)
                reply = reply_of(await asyncio.wait_for(ws.recv(), self.timeout))
            except (ConnectionClosed, OSError, TimeoutError) as error:
                self._ws = None
                if attempt == self.retries:
                    raise StreamClosed(f"stream lost after {attempt + 1} tries: {error}") from error
                await asyncio.sleep(min(2.0, 0.1 * 2**attempt))
                continue
            if "error" in reply:
                failure = ServiceError(reply)
                if failure.code == "sequence_unknown" and self.state and attempt < self.retries:
                    await self._resume(ws)
                    continue
                raise failure
            answer = Answer.of(reply)
            self.state = answer.state
            return answer
        raise StreamClosed("unreachable")  # pragma: no cover

    async def aclose(self) -> None:
        self._closed = True
        if self._ws is not None:
            await self._ws.close()
            self._ws = None
