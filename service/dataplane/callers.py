"""Who a request comes from, and what that caller may still do.

A caller is named by its API key when ``GNET_API_KEYS_FILE`` is set (every
model request must then send ``X-API-Key``; gRPC: the ``x-api-key``
metadata), else by its peer address (``peer:127.0.0.1``) — behind a proxy
every client then shares the proxy's address, which is why a deployment
with a proxy in front sets keys. The caller's name is the namespace of its
sequences (:mod:`service.sequences.engine`) and of its state tokens, so one
caller can neither see, step nor end another's sequence on any transport.

Quotas are per caller, so one caller at its quota leaves the others served:
live sequences (``GNET_CALLER_MAX_SEQUENCES``) and the bytes they hold
(``GNET_CALLER_SEQUENCE_MEMORY_MB``), both counted by the engine, starts per
second (``GNET_CALLER_STARTS_PER_S``, a token bucket here), the bytes of model
requests per second (``GNET_CALLER_BYTES_PER_S``: what parsing and featurizing
cost grows with, and they share one event loop) and open WebSocket streams
(``GNET_CALLER_MAX_WEBSOCKETS``) and gRPC streams (``GNET_CALLER_MAX_GRPC_STREAMS``). A
key's entry in the file may
override each one. The file::

    {"clients": [{"client": "robot-7", "key": "<at least 24 characters>",
                  "max_sequences": 100, "starts_per_s": 5, "max_websockets": 4,
                  "sequence_memory_mb": 16}]}
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from service.failures import QuotaExceeded, Unauthenticated
from service.settings import Settings

KEY_HEADER = "x-api-key"
MAX_BUCKETS = 100_000  # peer-address callers remembered for their start rate


@dataclass(frozen=True)
class Quotas:
    max_sequences: int
    starts_per_s: float
    max_websockets: int
    sequence_memory_mb: float
    bytes_per_s: float
    max_grpc_streams: int


class _Client(BaseModel):
    model_config = ConfigDict(extra="forbid")

    client: str = Field(pattern=r"^[A-Za-z0-9._-]{1,64}$")
    key: str = Field(min_length=24, max_length=512)
    max_sequences: int | None = Field(default=None, ge=1)
    starts_per_s: float | None = Field(default=None, gt=0)
    max_websockets: int | None = Field(default=None, ge=1)
    sequence_memory_mb: float | None = Field(default=None, gt=0)
    bytes_per_s: float | None = Field(default=None, ge=0)
    max_grpc_streams: int | None = Field(default=None, ge=1)


class _KeysFile(BaseModel):
    model_config = ConfigDict(extra="forbid")

    clients: list[_Client]


def _digest(key: str) -> bytes:
    # Looked up by hash: what a timing attack could learn is about the digest, not the key.
    return hashlib.sha256(key.encode("utf-8", "surrogateescape")).digest()


def load_keys(path: Path, defaults: Quotas) -> dict[bytes, tuple[str, Quotas]]:
    """Key digest → (caller name, quotas); ``ValueError`` naming the problem otherwise."""
    try:
        parsed = _KeysFile.model_validate_json(path.read_bytes())
    except OSError as error:
        raise ValueError(f"cannot read API keys file {path}: {error.strerror or error}") from error
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ValueError(f"API keys file {path}: {where}: {first['msg']}") from error
    keys: dict[bytes, tuple[str, Quotas]] = {}
    names: set[str] = set()
    for entry in parsed.clients:
        if entry.key.lower().startswith(("replace", "changeme", "change-me")):
            raise ValueError(
                f"API keys file {path}: client {entry.client!r} has an example key "
                "(deploy/api-keys.json.example): make a fresh one"
            )
        if entry.client in names or _digest(entry.key) in keys:
            raise ValueError(f"API keys file {path}: client {entry.client!r} or its key repeats")
        names.add(entry.client)
        quotas = Quotas(
            entry.max_sequences or defaults.max_sequences,
            entry.starts_per_s or defaults.starts_per_s,
            entry.max_websockets or defaults.max_websockets,
            entry.sequence_memory_mb or defaults.sequence_memory_mb,
            defaults.bytes_per_s if entry.bytes_per_s is None else entry.bytes_per_s,
            entry.max_grpc_streams or defaults.max_grpc_streams,
        )
        keys[_digest(entry.key)] = (f"key:{entry.client}", quotas)
    return keys


class Callers:
    """Identifies callers and keeps their per-second and per-connection counts."""

    def __init__(self, settings: Settings, clock: Callable[[], float] = time.monotonic) -> None:
        self.defaults = Quotas(
            settings.caller_max_sequences,
            settings.caller_starts_per_s,
            settings.caller_max_websockets,
            settings.caller_sequence_memory_mb,
            settings.caller_bytes_per_s,
            settings.caller_max_grpc_streams,
        )
        # One request of the largest body is always possible, however low the rate.
        self.max_body_bytes = settings.max_body_bytes
        self.max_wait_s = settings.caller_max_wait_s
        path = settings.api_keys_file
        self.keys = load_keys(path, self.defaults) if path is not None else None
        self._quotas: dict[str, Quotas] = {name: q for name, q in (self.keys or {}).values()}
        self.clock = clock
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()
        self._byte_buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()
        self._streams: dict[tuple[str, str], int] = {}

    def identify(self, sent: Sequence[str], peer: str | None) -> str:
        """The caller's name, from every value of the key header (or metadata) that came;
        :class:`Unauthenticated` when keys are on and they are not one valid key. The one
        rule of every transport: a key sent twice is refused, never read first or last."""
        if self.keys is None:
            return f"peer:{peer or 'unknown'}"
        if len(sent) > 1:
            raise Unauthenticated(
                f"{KEY_HEADER.title()} was sent {len(sent)} times: send one API key",
                field=KEY_HEADER,
            )
        key = sent[0] if sent else None
        if not key:
            raise Unauthenticated(
                f"an API key is required: send it as {KEY_HEADER.title()} (GNET_API_KEYS_FILE)",
                field=KEY_HEADER,
            )
        found = self.keys.get(_digest(key))
        if found is None:
            raise Unauthenticated("invalid API key", field=KEY_HEADER)
        return found[0]

    def quotas(self, caller: str) -> Quotas:
        return self._quotas.get(caller, self.defaults)

    def note_start(self, caller: str) -> None:
        """One sequence start, within the caller's starts per second (a token bucket whose
        burst is one second's worth)."""
        rate = self.quotas(caller).starts_per_s
        wait = _take(self._buckets, caller, 1, rate, rate, self.clock())
        if wait is not None:
            raise QuotaExceeded(
                f"caller {caller} starts sequences faster than its quota "
                f"GNET_CALLER_STARTS_PER_S = {rate:g} per second",
                code="start_rate_exceeded",
                field="start",
                retry_after_s=wait,
            )

    def bytes_wait(self, caller: str, size: int, waited: float = 0.0) -> float:
        """The seconds ``caller`` waits before ``size`` more bytes of a model request are
        read, those bytes taken from its byte rate now (the bucket may go into debt): a
        caller over its rate waits on itself instead of being refused, so a client that
        retries at once does not spend the server's time on refusals. The one policy of
        every transport and framing: a declared length is charged whole before its body is
        read, a chunked body chunk by chunk (``waited``: what its earlier chunks waited), a
        WebSocket message or a gRPC request as it comes. Past ``GNET_CALLER_MAX_WAIT_S`` of
        waiting in all, it is refused (:class:`QuotaExceeded`) and nothing is taken. The
        burst is a second's worth, and at least one largest body."""
        rate = self.quotas(caller).bytes_per_s
        if rate == 0:  # no byte rate (the default)
            return 0.0
        burst = max(rate, self.max_body_bytes)
        now = self.clock()
        tokens, last = self._byte_buckets.pop(caller, (burst, now))
        tokens = min(burst, tokens + (now - last) * rate)
        cost = min(size, burst)
        wait = max(0.0, (cost - tokens) / rate)
        if waited + wait > self.max_wait_s:
            self._byte_buckets[caller] = (tokens, now)
            raise QuotaExceeded(
                f"caller {caller} sends model requests faster than its quota "
                f"GNET_CALLER_BYTES_PER_S = {rate:g} bytes per second: this one would wait "
                f"{waited + wait:.1f} s, over GNET_CALLER_MAX_WAIT_S = {self.max_wait_s:g}",
                code="byte_rate_exceeded",
                field="body",
                retry_after_s=waited + wait - self.max_wait_s,
            )
        self._byte_buckets[caller] = (tokens - cost, now)
        while len(self._byte_buckets) > MAX_BUCKETS:
            self._byte_buckets.popitem(last=False)
        return wait

    def websocket(self, caller: str) -> AbstractContextManager[None]:
        """Hold one of the caller's WebSocket places while the connection is open."""
        limit = self.quotas(caller).max_websockets
        return self._stream(caller, "WebSocket", limit, "GNET_CALLER_MAX_WEBSOCKETS")

    def grpc_stream(self, caller: str) -> AbstractContextManager[None]:
        """Hold one of the caller's gRPC ``ModelStreamInfer`` places while the stream is open."""
        limit = self.quotas(caller).max_grpc_streams
        return self._stream(caller, "gRPC", limit, "GNET_CALLER_MAX_GRPC_STREAMS")

    @contextmanager
    def _stream(self, caller: str, kind: str, limit: int, setting: str) -> Iterator[None]:
        key = (caller, kind)
        open_now = self._streams.get(key, 0)
        if open_now >= limit:
            raise QuotaExceeded(
                f"caller {caller} has {open_now} {kind} streams open: the quota "
                f"{setting} = {limit} is reached",
                code="too_many_websockets" if kind == "WebSocket" else "too_many_streams",
            )
        self._streams[key] = open_now + 1
        try:
            yield
        finally:
            left = self._streams[key] - 1
            if left:
                self._streams[key] = left
            else:
                del self._streams[key]


def _take(
    buckets: OrderedDict[str, tuple[float, float]],
    caller: str,
    cost: float,
    rate: float,
    burst: float,
    now: float,
) -> float | None:
    """Take ``cost`` from the caller's bucket; None, or the seconds until it could."""
    tokens, last = buckets.pop(caller, (burst, now))
    tokens = min(burst, tokens + (now - last) * rate)
    if tokens < cost:
        buckets[caller] = (tokens, now)
        return (cost - tokens) / rate
    buckets[caller] = (tokens - cost, now)
    while len(buckets) > MAX_BUCKETS:
        buckets.popitem(last=False)  # the longest idle: its bucket was full again
    return None
