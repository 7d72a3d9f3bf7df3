"""What can go wrong in the service, said without any transport.

The registry, the batcher and the sequence engine raise these; each
transport maps them once — HTTP (:mod:`service.errors`) to a status and the
one error shape, gRPC (:mod:`service.grpc.status`) to a status code, the
WebSocket to an error message on the open connection. So the engine knows
nothing of HTTP, and every transport says the same thing about the same
failure. The hierarchy, httpx-style::

    ServiceError                  code, message, field, allowed, retry_after_s
    ├── NotFound                  404 · NOT_FOUND: an unknown model, version or alias
    ├── InvalidInput              422 · INVALID_ARGUMENT: a request that cannot be answered
    │   ├── InvalidStateToken     a state token that is forged, truncated, expired or not ours
    │   └── LimitExceeded         a request past a cost limit (the message names the setting)
    ├── SequenceUnknown           409 · FAILED_PRECONDITION: a step for no live sequence
    ├── QuotaExceeded             429 · RESOURCE_EXHAUSTED: a caller's quota, or a shared cap
    │   └── TooManySequences      the sequence cap (global, or the caller's) is reached
    ├── Unauthenticated           401 · UNAUTHENTICATED: API keys are on and none (or a bad
    │                             one) was sent
    ├── Unavailable               503 · UNAVAILABLE: no version loaded (yet), or it failed
    │   └── Overloaded            the server sheds this request (in-flight or queue bound)
    └── NonFiniteOutput           422 · INVALID_ARGUMENT: the model gave NaN or infinity

    ClientGone                    (499 in the access log) the client left before its answer

``code`` is the machine-readable name (``model_not_found``,
``sequence_unknown`` …), ``field`` names what was wrong in the request,
``allowed`` lists accepted values where there is a short list.
"""

from __future__ import annotations

from collections.abc import Sequence


class ServiceError(Exception):
    """Base class: a failure the caller should hear about, in their transport's terms."""

    default_code = "error"

    def __init__(
        self,
        message: str,
        *,
        code: str | None = None,
        field: str | None = None,
        allowed: Sequence[str] | None = None,
        retry_after_s: float | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.code = code or self.default_code
        self.field = field
        self.allowed = list(allowed) if allowed is not None else None
        self.retry_after_s = retry_after_s


class NotFound(ServiceError):
    default_code = "not_found"


class InvalidInput(ServiceError):
    default_code = "invalid_request"


class InvalidStateToken(InvalidInput):
    default_code = "invalid_state"


class LimitExceeded(InvalidInput):
    default_code = "limit_exceeded"


class SequenceUnknown(ServiceError):
    """A step for a sequence that is not live; ``reason`` says why (the client's next move)."""

    default_code = "sequence_unknown"

    def __init__(self, model: str, sequence_id: str, reason: str) -> None:
        hint = "start it again, with the last state token to resume"
        super().__init__(
            f"sequence {sequence_id!r} of model {model!r} is not live ({reason}): {hint}",
            field="sequence_id",
        )
        self.reason = reason


class QuotaExceeded(ServiceError):
    default_code = "quota_exceeded"


class TooManySequences(QuotaExceeded):
    default_code = "too_many_sequences"


class Unauthenticated(ServiceError):
    default_code = "unauthorized"


class Unavailable(ServiceError):
    default_code = "model_unavailable"


class Overloaded(Unavailable):
    default_code = "overloaded"


class NonFiniteOutput(ServiceError):
    default_code = "non_finite_output"


class ClientGone(Exception):
    """The client left before its answer (while its request waited for a turn): there is
    nobody to tell, so no transport answers it; HTTP logs it as 499, as nginx does."""


def version_not_found(name: str, version: int, versions: Sequence[int]) -> NotFound:
    """An unknown version number, listing those the model has."""
    return NotFound(
        f"model {name!r} has no version {version}",
        code="version_not_found",
        field="version",
        allowed=[str(v) for v in versions],
    )


IN_THE_LOG = "details in the server log"


def public(error: BaseException) -> str:
    """What a client is told of a backend failure: its kind, never its text (paths, bucket
    keys, endpoints), which the server logs instead, under the request id."""
    return f"{type(error).__name__}; {IN_THE_LOG}"
