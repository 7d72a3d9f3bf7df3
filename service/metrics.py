"""Prometheus metrics of one app: requests, latency, model loads and what is served.

Each app owns its own ``CollectorRegistry`` (not the process-global one), so
that several apps in one process — tests do that — never collide, and
``/metrics`` shows exactly this app's numbers. Label values are bounded: the
route is the route *template*, and model and version are only filled in once
a request has been resolved to a served model (a client cannot mint label
values by asking for made-up names).
"""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

LATENCY_BUCKETS = (0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0)


class Metrics:
    """The collectors; the middleware and the registry update them."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "gnet_requests_total",
            "HTTP requests answered, by route template, model, version and status.",
            ["route", "model", "version", "status"],
            registry=self.registry,
        )
        self.latency = Histogram(
            "gnet_request_duration_seconds",
            "Time from request to response, by route template, model and version.",
            ["route", "model", "version"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.model_loads = Counter(
            "gnet_model_loads_total",
            "Model version loads (verify, open, warm up), by outcome: loaded or failed.",
            ["model", "version", "outcome"],
            registry=self.registry,
        )
        self.model_load_failures = Counter(
            "gnet_model_load_failures_total",
            "Model version loads that failed, by reason (e.g. ChecksumMismatchError).",
            ["model", "version", "reason"],
            registry=self.registry,
        )
        self.load_seconds = Histogram(
            "gnet_model_load_duration_seconds",
            "Time to verify, open and warm up one model version.",
            ["model"],
            registry=self.registry,
        )
        self.serving_version = Gauge(
            "gnet_model_serving_version",
            "The version answering requests that name no version or alias.",
            ["model"],
            registry=self.registry,
        )
        self.sequences_live = Gauge(
            "gnet_sequences_live",
            "Live sequences (keyframe-at-a-time), by model.",
            ["model"],
            registry=self.registry,
        )
        self.sequences_started = Counter(
            "gnet_sequences_started_total",
            "Sequences started, by model and how: new, or resumed from a state token.",
            ["model", "how"],
            registry=self.registry,
        )
        self.sequences_ended = Counter(
            "gnet_sequences_ended_total",
            "Sequences ended by their client.",
            ["model"],
            registry=self.registry,
        )
        self.sequences_expired = Counter(
            "gnet_sequences_expired_total",
            "Sequences expired after GNET_SEQUENCE_IDLE_S without a step.",
            ["model"],
            registry=self.registry,
        )
        self.sequences_refused = Counter(
            "gnet_sequences_refused_total",
            "Sequence starts refused because GNET_MAX_SEQUENCES were live.",
            ["model"],
            registry=self.registry,
        )
        self.messages = Counter(
            "gnet_stream_messages_total",
            "Messages answered on streaming transports (WebSocket, gRPC), by transport, "
            "method, model, version and outcome (ok or the error code).",
            ["transport", "method", "model", "version", "outcome"],
            registry=self.registry,
        )
        self.message_latency = Histogram(
            "gnet_stream_message_duration_seconds",
            "Time to answer one message of a streaming transport, or one gRPC call.",
            ["transport", "method"],
            buckets=LATENCY_BUCKETS,
            registry=self.registry,
        )
        self.model_calls = Counter(
            "gnet_model_calls_total",
            "Calls into the predict path, by whether they ran inside an admitted request "
            '(admitted="false" means a transport reached a predictor around admission).',
            ["admitted"],
            registry=self.registry,
        )
        self.bodies_parsed = Counter(
            "gnet_bodies_parsed_total",
            "/v1 model request bodies parsed in full, by schema (a body refused from its "
            "object count is not).",
            ["body"],
            registry=self.registry,
        )
        self.ready = Gauge(
            "gnet_ready", "1 once every default model is loaded and warm.", registry=self.registry
        )

    def exposition(self) -> bytes:
        return generate_latest(self.registry)
