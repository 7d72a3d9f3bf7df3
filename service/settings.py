"""Every knob of the service, read from the environment by ONE settings class.

Each field is ``GNET_<NAME>`` in the environment (``GNET_STORE``,
``GNET_ADMIN_TOKEN`` …); ``gnet serve`` flags override them. Nothing else in
the service reads ``os.environ``, so what a deployment can change is exactly
this list (tabulated in ``service/README.md``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from model_store import Tag, default_store_url

LogLevel = Literal["debug", "info", "warning", "error"]

# Sequence keys printed in this repository's documents and examples: never a real secret.
EXAMPLE_KEYS = frozenset(
    {
        "replace-me-with-a-key-of-at-least-32-bytes",
        "change-me-change-me-change-me-change-me",
    }
)


class Settings(BaseSettings):
    """Configuration of one service process (see the module docstring)."""

    model_config = SettingsConfigDict(env_prefix="GNET_", extra="ignore", frozen=True)

    store: str = Field(
        default_factory=default_store_url,
        description="Model store: a folder or s3://bucket/prefix (GNET_STORE; AWS_* configure S3).",
    )
    cache_dir: Path | None = Field(
        default=None,
        description="Verified local cache of versions (GNET_CACHE_DIR): every version is "
        "downloaded, checked and renamed in here before it loads; with it a replica starts and "
        "keeps serving while the object store is down. Unset: load straight from the store.",
    )
    cache_max_mb: float | None = Field(
        default=None,
        gt=0,
        description="Bound of the cache (GNET_CACHE_MAX_MB, megabytes of 10^6 bytes): least "
        "recently loaded versions go first, never one an alias names, the service serves or "
        "loads, or a live sequence runs on. Unset: never evicted.",
    )
    models: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Models to serve, comma-separated; empty: every model in the store.",
    )
    required_models: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Models without which the replica is not ready, comma-separated; "
        "empty: ready once any served model is (one bad model of several is named in "
        "/readyz, not a reason to take the replica out).",
    )
    admin_token: SecretStr | None = Field(
        default=None,
        description="Bearer token of the admin endpoints; unset: they answer 403.",
    )
    max_body_bytes: int = Field(default=1 << 20, ge=1, description="Request body limit (413).")
    max_keyframes: int = Field(default=256, ge=1, description="Keyframes per sequence.")
    max_nodes: int = Field(default=256, ge=1, description="Nodes per keyframe.")
    max_edges: int = Field(default=1024, ge=1, description="Edges per keyframe (422).")
    max_request_edges: int = Field(
        default=24_576, ge=1, description="Edges of all keyframes of one request together (422)."
    )
    max_request_work: int = Field(
        default=32_768,
        ge=1,
        description="Work budget of one request: nodes + edges of every keyframe it carries "
        "(v2: N + E of its tensors), what validation and featurization cost grows with (422).",
    )
    max_inflight: int = Field(
        default=32,
        ge=1,
        description="Model requests (predict, infer, sequence steps, on every transport) in "
        "progress at once; one more is shed with 503 and Retry-After.",
    )
    running_requests: int = Field(
        default=8,
        ge=1,
        description="Admitted model requests that parse and run at once; the others wait "
        "for their turn, given fairly by cost over per-caller queues "
        "(service/dataplane/admission.py).",
    )
    caller_max_wait_s: float = Field(
        default=10.0,
        ge=0,
        description="How long a caller over its byte rate (GNET_CALLER_BYTES_PER_S) waits "
        "for it before its request is read; past it the request is refused (429).",
    )
    caller_max_inflight: int = Field(
        default=16,
        ge=1,
        description="Model requests of one caller in progress at once (503 and Retry-After).",
    )
    max_connections: int = Field(
        default=512,
        ge=1,
        description="Open HTTP and WebSocket connections; past it a request is a 503, "
        "except /healthz, /readyz and the v2 health probes, answered on every connection.",
    )
    max_header_bytes: int = Field(
        default=16_384,
        ge=1024,
        description="All request headers together, counted while they arrive (431 and the "
        "connection closed).",
    )
    header_timeout_s: float = Field(
        default=10.0,
        gt=0,
        description="A request's line and headers must be complete this long after its "
        "connection opened (or its first byte on a kept-alive connection); else closed.",
    )
    body_timeout_s: float = Field(
        default=10.0,
        gt=0,
        description="Grace a request body has before GNET_BODY_MIN_BYTES_PER_S applies (408).",
    )
    body_min_bytes_per_s: float = Field(
        default=1024.0,
        ge=0,
        description="Average rate a request body must keep after its grace (408 and closed).",
    )
    keep_alive_s: int = Field(
        default=5, ge=1, description="An idle kept-alive connection is closed after this."
    )
    max_json_depth: int = Field(
        default=32,
        ge=4,
        le=200,
        description="Nesting depth of a JSON body or message (422); pydantic-core stops at 200.",
    )
    max_batch: int = Field(default=64, ge=1, description="Instances (graphs) per batch.")
    max_loaded_versions: int = Field(
        default=4,
        ge=0,
        description="Non-default versions kept loaded per model (LRU; one a live sequence "
        "runs on is never let go: GNET_MODEL_MEMORY_MB bounds those).",
    )
    model_memory_mb: float = Field(
        default=384,
        gt=0,
        description="What loaded model versions may hold together (each measured as it "
        "loads): a version asked for past it lets unpinned ones go, else is a 429.",
    )
    reload_interval_s: float = Field(default=1.0, gt=0, description="Store poll interval.")
    reload_retry_s: float = Field(
        default=30.0, ge=0, description="Wait before retrying a version that failed to load."
    )
    host: str = Field(default="127.0.0.1", description="Address to listen on.")
    port: int = Field(default=8000, ge=0, le=65535, description="Port (0: any free port).")
    ort_threads: int = Field(
        default=1, ge=0, description="onnxruntime intra-op threads per session (0: its default)."
    )
    ort_chunk: int = Field(
        default=16,
        ge=1,
        description="Windows per onnxruntime call; larger batches run as several calls.",
    )
    grpc_port: int = Field(
        default=8001,
        ge=0,
        le=65535,
        description="Port of the v2 gRPC server beside HTTP (0: any free port).",
    )
    sequence_idle_s: float = Field(
        default=60.0, gt=0, description="A live sequence without a step this long expires."
    )
    max_sequences: int = Field(
        default=10_000, ge=1, description="Live sequences at most; a start past it is refused."
    )
    sequence_memory_mb: float = Field(
        default=256,
        gt=0,
        description="What all live sequences may hold together (their estimated bytes); a "
        "start or a step past it is refused with 429.",
    )
    max_sequence_bytes: int = Field(
        default=1 << 20,
        ge=1024,
        description="What one live sequence may hold (estimated bytes); a step that would "
        "grow it past this is refused with 422 limit_exceeded.",
    )
    max_state_token_bytes: int = Field(
        default=256 << 10,
        ge=1024,
        description="The largest state token issued, and accepted back; a step whose token "
        "would be larger is refused with 422 limit_exceeded.",
    )
    sequence_token_ttl_s: float = Field(
        default=3600.0, gt=0, description="A state token older than this is refused (422)."
    )
    sequence_key: Annotated[list[SecretStr], NoDecode] = Field(
        default_factory=list,
        description="AEAD keys of state tokens, comma-separated, each at least 32 bytes: the "
        "first encrypts, all decrypt (rotation); replicas sharing them resume each other's "
        "sequences (unset: a random key per process, and a warning).",
    )
    api_keys_file: Path | None = Field(
        default=None,
        description="JSON file of API keys, each naming a client and its quotas; set: every "
        "model request needs X-API-Key. Unset: the caller is the peer address.",
    )
    caller_max_sequences: int = Field(
        default=1000, ge=1, description="Live sequences per caller (429; keys may override)."
    )
    caller_starts_per_s: float = Field(
        default=50.0, gt=0, description="Sequence starts per second per caller (429)."
    )
    caller_sequence_memory_mb: float = Field(
        default=64,
        gt=0,
        description="What one caller's live sequences may hold together (estimated; 429).",
    )
    caller_bytes_per_s: float = Field(
        default=0,
        ge=0,
        description="Bytes of model requests (bodies, WebSocket and gRPC messages) one "
        "caller may send per second (429 and Retry-After; a burst of one largest body). "
        "0: no limit — the default, since behind a proxy without API keys every client is "
        "one caller; set it (or per key) where callers are told apart.",
    )
    caller_max_websockets: int = Field(
        default=16, ge=1, description="Open WebSocket streams per caller (close 1008)."
    )
    caller_max_grpc_streams: int = Field(
        default=16,
        ge=1,
        description="Open gRPC ModelStreamInfer streams per caller (RESOURCE_EXHAUSTED).",
    )
    ws_max_queue: int = Field(
        default=4,
        ge=1,
        description="WebSocket messages read ahead per connection; past it the server stops "
        "reading (back-pressure on the sender).",
    )
    ws_allowed_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Origins a browser WebSocket may come from, comma-separated; the "
        "server's own host always passes, a client sending no Origin too ('*': any).",
    )
    log_level: LogLevel = "info"
    micro_batch: bool = Field(
        default=True,
        description="Run concurrent /predict requests of one model version as one batch.",
    )
    micro_batch_max: int = Field(default=32, ge=1, description="Windows per micro-batch.")
    micro_batch_queue: int = Field(
        default=256,
        ge=1,
        description="Items waiting per micro-batch queue (and one-off calls waiting for a "
        "batch thread); one more is shed with 503 and Retry-After.",
    )
    micro_batch_wait_ms: float = Field(
        default=0.0,
        ge=0,
        le=1000,
        description="How long the first request waits for company when no batch is running "
        "(0: never).",
    )
    bench_echo: bool = Field(
        default=False,
        description="Mount POST /v1/models/{name}/echo: the predict route minus the model "
        "(benchmarks only).",
    )

    demo_examples: Path | None = Field(
        default=None,
        description="Folder of sequence JSON files (`gnet export-demo --all`) offered by /demo.",
    )
    demo_images: Path | None = Field(
        default=None,
        description="The dataset's maniac_keyframes folder: /demo shows each keyframe's image.",
    )

    @field_validator("demo_examples", "demo_images", "api_keys_file", mode="before")
    @classmethod
    def _empty_is_unset(cls, value: object) -> object:
        return None if isinstance(value, str) and not value.strip() else value

    @field_validator("demo_examples", "demo_images")
    @classmethod
    def _existing_folder(cls, value: Path | None) -> Path | None:
        """A folder that exists, resolved once (what is served is listed from it)."""
        if value is None:
            return None
        if not value.is_dir():
            raise ValueError(f"{value} is not a folder")
        return value.resolve()

    @field_validator("store", mode="before")
    @classmethod
    def _store_text(cls, value: object) -> object:
        """A folder may be given as a ``Path``; the store is a URL or a folder, kept as text."""
        return os.fspath(value) if isinstance(value, os.PathLike) else value

    @field_validator(
        "models", "required_models", "ws_allowed_origins", "sequence_key", mode="before"
    )
    @classmethod
    def _split(cls, value: object) -> object:
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @field_validator("models", "required_models")
    @classmethod
    def _valid_names(cls, value: list[str]) -> list[str]:
        for name in value:
            Tag(name)  # validates the name as the store does
        return list(dict.fromkeys(value))

    @field_validator("sequence_key")
    @classmethod
    def _long_keys(cls, value: list[SecretStr]) -> list[SecretStr]:
        for i, key in enumerate(value):
            secret = key.get_secret_value()
            size = len(secret.encode())
            if size < 32:
                raise ValueError(f"key {i + 1} is {size} bytes: a key needs at least 32")
            if secret in EXAMPLE_KEYS or secret.lower().startswith(("replace-me", "changeme")):
                raise ValueError(
                    f"key {i + 1} is a published example key (deploy/sequence.env.example): "
                    "anyone could forge state tokens with it; make a fresh one "
                    "(python -c 'import secrets; print(secrets.token_urlsafe(32))')"
                )
        return value

    @property
    def state_token_limit(self) -> int:
        """The largest token issued and accepted: never more than half a body, so that a
        step carrying the token and a keyframe fits the body limit (it is resumed with)."""
        return min(self.max_state_token_bytes, self.max_body_bytes // 2)

    @field_validator("admin_token")
    @classmethod
    def _no_empty_token(cls, value: SecretStr | None) -> SecretStr | None:
        """An empty ``GNET_ADMIN_TOKEN=`` means no token, never "the empty token"."""
        if value is not None and not value.get_secret_value().strip():
            return None
        return value
