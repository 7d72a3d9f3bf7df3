"""The synchronous client: httpx for REST, ``websockets``' sync client for streams."""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Iterator
from typing import Any

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from gnet_client._answers import Answer, as_json
from gnet_client._errors import ServiceError, StreamClosed


def stream_url(base: str, model: str, version: int | None, alias: str | None) -> str:
    url = f"{base.rstrip('/').replace('http', 'ws', 1)}/v1/models/{model}/stream"
    query = [f"version={version}"] if version is not None else []
    query += [f"alias={alias}"] if alias is not None else []
    return url + ("?" + "&".join(query) if query else "")


def reply_of(text: str | bytes) -> dict[str, Any]:
    reply: dict[str, Any] = json.loads(text)
    return reply


class Client:
    """The v1 API of one service (see the package docstring)."""

    def __init__(self, url: str, *, timeout: float = 30.0, retries: int = 3) -> None:
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.retries = retries
        self._http = httpx.Client(base_url=self.url, timeout=timeout)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def predict(
        self, sequence: Any, model: str, *, version: int | None = None, alias: str | None = None
    ) -> Answer:
        """Both heads' answer after the last keyframe of ``sequence`` (``POST …/predict``)."""
        params = {k: v for k, v in (("version", version), ("alias", alias)) if v is not None}
        response = self._http.post(
            f"/v1/models/{model}/predict", json=as_json(sequence), params=params
        )
        if response.status_code != 200:
            raise ServiceError(response.json(), response.status_code)
        return Answer.of(response.json())

    def stream(self, model: str, *, version: int | None = None, alias: str | None = None) -> Stream:
        """A keyframe-at-a-time sequence over the WebSocket (use it as a context manager)."""
        return Stream(stream_url(self.url, model, version, alias), self.timeout, self.retries)


class Stream:
    """One sequence; :meth:`send` a keyframe, get its answer. Resumes by itself."""

    def __init__(self, url: str, timeout: float, retries: int) -> None:
        self.url, self.timeout, self.retries = url, timeout, retries
        self.state: str | None = None
        """The last answer's state token: where a resume starts."""
        self.resumes = 0
        self._ws: ClientConnection | None = None
        self._closed = False

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Answer]:
        raise TypeError("iterate over stream.feed(keyframes)")

    def feed(self, keyframes: Iterable[Any]) -> Iterator[Answer]:
        """The answer for each keyframe, in order, as each one is read."""
        for keyframe in keyframes:
            yield self.send(keyframe)

    def _connection(self) -> ClientConnection:
        if self._closed:
            raise StreamClosed("the stream is closed")
        if self._ws is None:
            self._ws = connect(self.url, open_timeout=self.timeout)
            if self.state is not None:  # a new connection carries on from the last answer
                self._resume(self._ws)
        return self._ws

    def _resume(self, ws: ClientConnection) -> None:
        ws.send(json.dumps({"control": "resume", "state": self.state}))
        reply = reply_of(ws.recv(timeout=self.timeout))
        if "error" in reply:
            raise ServiceError(reply)
        self.resumes += 1

    def send(self, keyframe: Any) -> Answer:
        message = json.dumps(as_json(keyframe))
        for attempt in range(self.retries + 1):
            try:
                ws = self._connection()
                ws.send(message)
                reply = reply_of(ws.recv(timeout=self.timeout))
            except (ConnectionClosed, OSError, TimeoutError) as error:
                self._ws = None  # reconnect (any replica sharing the key), then resume
                if attempt == self.retries:
                    raise StreamClosed(f"stream lost after {attempt + 1} tries: {error}") from error
                time.sleep(min(2.0, 0.1 * 2**attempt))
                continue
            if "error" in reply:
                failure = ServiceError(reply)
                if failure.code == "sequence_unknown" and self.state and attempt < self.retries:
                    self._resume(ws)  # expired or lost: carry on from the last token
                    continue
                raise failure
            answer = Answer.of(reply)
            self.state = answer.state
            return answer
        raise StreamClosed("unreachable")  # pragma: no cover

    def end(self) -> None:
        """End the sequence on the server (closing does too)."""
        if self._ws is not None:
            self._ws.send(json.dumps({"control": "end"}))
            self._ws.recv(timeout=self.timeout)

    def close(self) -> None:
        self._closed = True
        if self._ws is not None:
            self._ws.close()
            self._ws = None
