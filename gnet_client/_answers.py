"""The answers of the v1 API as small read-only objects."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class HeadAnswer:
    label: str
    probabilities: dict[str, float]


@dataclass(frozen=True)
class Answer:
    """One prediction, or one step of a stream (``step`` and ``state`` then set)."""

    model: str
    version: int
    recognition: HeadAnswer
    prediction: HeadAnswer | None
    step: int | None = None
    state: str | None = None
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def of(cls, body: dict[str, Any]) -> Answer:
        def head(value: Any) -> HeadAnswer | None:
            return HeadAnswer(value["label"], dict(value["probabilities"])) if value else None

        recognition = head(body["recognition"])
        assert recognition is not None
        return cls(
            model=body["model"],
            version=int(body["version"]),
            recognition=recognition,
            prediction=head(body.get("prediction")),
            step=body.get("step"),
            state=body.get("state"),
            raw=body,
        )


def as_json(value: Any) -> Any:
    """A keyframe or sequence as JSON: a pydantic model (``scene_graph``) or a plain dict."""
    dump = getattr(value, "model_dump", None)
    return dump(mode="json") if callable(dump) else value
