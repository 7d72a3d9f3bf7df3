"""A large ``/v1`` sequence or batch body parsed keyframe by keyframe, so that no one call
holds the interpreter for the whole body.

pydantic-core validates a body in one call that keeps the GIL: the noisy neighbour's
heaviest admitted ``/predict`` (16 keyframes of 33 nodes and 1,024 edges, 1 MB) held it
for 24 ms (63 ms on a loaded machine) in the worker thread that parses large bodies, and
the event loop could not run meanwhile. Here each keyframe is validated from its own bytes
by the same parser (JSON mode: the same rules, about the same time in all): between two
such calls, about 1.5 ms each, the worker thread lets the loop run. (It did not, by
itself, bring the noisy neighbour's p99 down: ``benchmarks/results/request-path.md``.)

The keyframes are found in the bytes with numpy: outside strings (a body with no
backslash has no escaped quote, so quotes pair up), the nesting depth at every byte;
an object opened at depth 3 is a keyframe of the ``keyframes`` array. What lies
around them (the envelope, each keyframe written ``{}``) is then validated whole as
the sequence, which checks that it is the plain two-member object this reading
assumes and runs the sequence's own checks on the right number of keyframes.

It is a faster path, never a different answer: a body it is not sure of (a
backslash, an object where no keyframe can be, any validation error) makes it
return None, and the caller parses the body whole, which accepts or refuses it in its
own words (``tests/test_piecewise_body.py`` compares the two).

Between two keyframes the parse is also *courteous* (:class:`Courtesy`): while other
requests are in progress it sleeps for twice as long as its last keyframe took (at most
5 ms), so a large body takes at most about a third of the interpreter from the requests
beside it instead of half of it in the interpreter's 5 ms turns; with none beside it, it
goes straight on. Beside the noisy neighbour's abuser (three such bodies a second) the good
clients' p99 was ×1.74–×2.41 of their p99 alone in four alternating pairs against ×2.18–×2.99
without it (``benchmarks/results/noisy-courtesy-ab-s17.json``, ``request-path.md``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np
from pydantic import BaseModel, TypeAdapter, ValidationError

from scene_graph import Keyframe, Sequence
from service.schemas import BatchRequest

_KEYFRAME: TypeAdapter[Keyframe] = TypeAdapter(Keyframe)
_SEQUENCE: TypeAdapter[Sequence] = TypeAdapter(Sequence)
_BATCH: TypeAdapter[BatchRequest] = TypeAdapter(BatchRequest)
E = TypeVar("E", bound=BaseModel)
_KEYFRAME_DEPTH = 3  # the body's object, its keyframes array, a keyframe
_QUOTE, _BRACE, _CLOSING_BRACE = ord('"'), ord("{"), ord("}")


def _table(characters: bytes) -> np.ndarray:
    table = np.zeros(256, dtype=bool)
    table[list(characters)] = True
    return table


_OPENS, _CLOSES = _table(b"{["), _table(b"}]")
_STRUCTURAL = _table(b'"{}[]')


def keyframe_spans(raw: bytes, depth: int = _KEYFRAME_DEPTH) -> list[tuple[int, int]] | None:
    """Where each object opened at ``depth`` begins and ends (end exclusive), in order;
    None for a body with a backslash (its quotes need not pair up)."""
    if b"\\" in raw:
        return None
    data = np.frombuffer(raw, dtype=np.uint8)
    at = np.flatnonzero(_STRUCTURAL[data])  # only quotes and brackets matter
    chars = data[at]
    quote = chars == _QUOTE
    outside = ((np.cumsum(quote) & 1) == 0) & ~quote  # a closing quote counts as inside
    opens = _OPENS[chars] & outside
    closes = _CLOSES[chars] & outside
    level = np.cumsum(opens.astype(np.int32) - closes.astype(np.int32))  # after each one
    starts = at[opens & (chars == _BRACE) & (level == depth)]
    ends = at[closes & (chars == _CLOSING_BRACE) & (level == depth - 1)]
    if len(starts) != len(ends) or np.any(ends < starts):
        return None
    return list(zip(starts.tolist(), (ends + 1).tolist(), strict=True))


def _envelope(raw: bytes, spans: list[tuple[int, int]]) -> bytes:
    """``raw`` with every span written ``{}``."""
    pieces, at = [], 0
    for start, end in spans:
        pieces += [raw[at:start], b"{}"]
        at = end
    pieces.append(raw[at:])
    return b"".join(pieces)


Between = Callable[[float], None]  # called between two keyframes with the last one's seconds


class Courtesy:
    """Between two keyframes, the interpreter left to the other requests in progress
    (``others()``) for ``share`` times as long as the last keyframe took, at most
    ``most_s``; with none in progress, nothing."""

    def __init__(
        self, others: Callable[[], bool], share: float = 2.0, most_s: float = 0.005
    ) -> None:
        self.others = others
        self.share = share
        self.most_s = most_s

    def __call__(self, spent_s: float) -> None:
        if self.others():
            time.sleep(min(self.share * spent_s, self.most_s))


def _pieces(
    raw: bytes,
    depth: int,
    envelope_of: TypeAdapter[E],
    keyframes_in: Callable[[E], int],
    between: Between | None,
) -> tuple[E, list[Keyframe]] | None:
    """The envelope (every keyframe written ``{}``, validated whole, so the body's own
    checks run on the right count of keyframes and anything unexpected refuses it) and
    each keyframe at ``depth`` validated from its own bytes, ``between`` called after
    each but the last; None if any step fails."""
    spans = keyframe_spans(raw, depth)
    if not spans:
        return None
    try:
        envelope = envelope_of.validate_json(_envelope(raw, spans))
        if keyframes_in(envelope) != len(spans):
            return None
        keyframes = []
        for i, (start, end) in enumerate(spans):
            began = time.perf_counter()
            keyframes.append(_KEYFRAME.validate_json(raw[start:end]))
            if between is not None and i + 1 < len(spans):
                between(time.perf_counter() - began)
        return envelope, keyframes
    except ValidationError:
        return None


def sequence_in_pieces(raw: bytes, between: Between | None = None) -> Sequence | None:
    """The sequence body ``raw`` parsed a keyframe at a time (``between`` called between
    two of them: a :class:`Courtesy`); None where only the whole-body parse can say (see
    the module docstring)."""
    found = _pieces(raw, _KEYFRAME_DEPTH, _SEQUENCE, lambda s: len(s.keyframes), between)
    if found is None:
        return None
    envelope, keyframes = found
    return envelope.model_copy(update={"keyframes": keyframes})


def batch_in_pieces(raw: bytes, between: Between | None = None) -> BatchRequest | None:
    """A ``/predict/batch`` body read the same way: its instances' keyframes, in order,
    are the objects two levels deeper than a sequence's (the instances array, an
    instance)."""
    found = _pieces(
        raw,
        _KEYFRAME_DEPTH + 2,
        _BATCH,
        lambda b: sum(len(s.keyframes) for s in b.instances),
        between,
    )
    if found is None:
        return None
    envelope, keyframes = found
    given = iter(keyframes)
    instances = [
        s.model_copy(update={"keyframes": [next(given) for _ in s.keyframes]})
        for s in envelope.instances
    ]
    return envelope.model_copy(update={"instances": instances})
