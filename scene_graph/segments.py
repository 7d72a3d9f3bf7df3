"""The answer as segments: an online decoder over a model's per-keyframe probabilities.

A per-keyframe answer flickers: a stream model's argmax breaks a true segment
into pieces, and a robot acting on "the action just changed" acts on noise.
Two rules (``SegmentDecoding.rule``), both over ``p̃ = floor + (1 - floor) · p``
(``floor`` bounds what one keyframe's zero can cost):

* ``margin``: the answer changes only where the keyframe's leading class beats
  the current one by ``switch_cost`` nats, ``log p̃_best(t) - log p̃_now(t) > C``,
  and the new segment begins at that keyframe. For a model whose probabilities
  already hold the segment's whole evidence (the segment chain's,
  scene_graph/segment_chain.py) this is all the decoding it needs: summing
  them again would count a segment's first, least informed keyframes once
  more for every keyframe after them.
* ``sticky``: for each class k the score of the best labelling of the keyframes
  so far that ends in k, where every change of label costs C::

      s_k(t) = log p̃_k(t) + max(s_k(t-1), max_{j≠k} s_j(t-1) - C)

  answering ``argmax_k s_k(t)``: the max-product filter of a "sticky" hidden
  Markov model, for probabilities of each keyframe by itself. Inside a segment
  the answer is the class with the most evidence since the segment began; a new
  class takes over once its evidence since the boundary beats the incumbent's
  by C. The segment's start is the keyframe where the winning class's best
  labelling entered it, so a boundary found three keyframes late is still
  placed where it happened.

A keyframe that brings no new evidence (the scene graph of the one before, sent
again: the chain did not move) is counted, for the indices, but not scored, so
a client that sends each keyframe twice gets the answers it gets sending it once.
Where the scene turns over (the model's segment chain restarts,
scene_graph/segment_chain.py) every class starts again from that keyframe's
evidence alone, as at the first keyframe: a new segment begins there unless the
same action wins again.

Under the margin rule a segment's first keyframes may *settle* (``settle_keyframes``
m, ``settle_cost`` C'): for the m fresh keyframes after the sequence's start or a
restart, the answer changes only on a lead of C'. What answers a young segment has
read little of it, and look-alike actions trade the lead there: on the folds'
validation streams, three keyframes at C' = 1 nat cut the pieces a segment breaks
into (carried edit +2.7, cut +4.3, 3 seeds) for no keyframe accuracy.

And for the first ``young_keyframes`` of a segment, an action whose
``young_reliability`` at that age (the share of keyframes it was right where it led
there, on held-out training demos: training/families/reliability.py) is below
``reliability_floor`` does not take the answer, at a restart either: the answer
stays with the action before until the segment is older or another one leads. On
the folds' validation streams the model's *pushing* in a segment's first three
keyframes was right about a third of the time (the hand moves an object before the
action shows what for) and started many false segments; held back there, carried
edit +1.2 and F1@25 +1.3 for no keyframe accuracy (3 seeds).

The state is a float32 vector of ``2 K + 6`` values (the sticky rule's scores and
each class's entry keyframe, and the keyframes read, the current action and its
start, the last ended segment's action, start and end), one more before the last
six where segments settle or are young (the fresh keyframes read since the segment
began),
carried in a sequence's state like the chain's counters; indices are exact up to
2^24 keyframes.
Training and the service fold the same :meth:`SegmentDecoder.step`, so what
``gnet cv`` scores is what a stream is answered.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

HEADER = 6  # keyframes read, current action, its start, ended action, start, end
NONE = -1.0


class SegmentDecoding(BaseModel):
    """The decoder's parameters, stored with the model (``ChainSpec.segments``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    switch_cost: float = Field(
        gt=0,
        le=100,
        description="Evidence (nats) a new action must lead the current one by before the "
        "answer changes (sticky: gained since it began): higher is steadier and later.",
    )
    rule: Literal["sticky", "margin"] = Field(
        default="sticky",
        description="sticky: each class's evidence summed over the segment; margin: this "
        "keyframe's lead alone (for probabilities that already hold the segment's evidence).",
    )
    floor: float = Field(
        default=0.02,
        gt=0,
        lt=1,
        description="Probabilities are read as floor + (1 - floor) p: what a keyframe's zero "
        "costs is bounded by -log(floor).",
    )
    settle_keyframes: int = Field(
        default=0,
        ge=0,
        le=1000,
        description="margin rule: the fresh keyframes after a segment begins (the sequence's "
        "start or a restart) during which the answer changes only on a lead of settle_cost.",
    )
    settle_cost: float | None = Field(
        default=None,
        gt=0,
        le=100,
        description="The lead (nats) a segment's first settle_keyframes need (with them).",
    )

    young_keyframes: int = Field(
        default=0,
        ge=0,
        le=100,
        description="margin rule: the fresh keyframes after a segment begins during which an "
        "action whose young_reliability there is below reliability_floor does not take the "
        "answer (0: none).",
    )
    young_reliability: list[list[float]] | None = Field(
        default=None,
        description="Per class (rows, the model's class order), per segment age 0 .. "
        "young_keyframes - 1: the share of keyframes that class was right where it led, on "
        "held-out training demos (the family estimates it when it trains).",
    )
    reliability_floor: float | None = Field(
        default=None,
        gt=0,
        lt=1,
        description="The young_reliability an action needs to take the answer in a young "
        "segment (with young_keyframes).",
    )

    @model_validator(mode="after")
    def _settling_needs_the_margin_rule(self) -> SegmentDecoding:
        if self.settle_keyframes and self.rule != "margin":
            raise ValueError("settle_keyframes needs the margin rule")
        if bool(self.settle_keyframes) != (self.settle_cost is not None):
            raise ValueError("settle_keyframes and settle_cost are given together")
        young = (self.young_reliability is not None, self.reliability_floor is not None)
        if young != (bool(self.young_keyframes),) * 2:
            raise ValueError(
                "young_keyframes, young_reliability and reliability_floor are given together"
            )
        if self.young_keyframes and self.rule != "margin":
            raise ValueError("young_keyframes needs the margin rule")
        for k, row in enumerate(self.young_reliability or []):
            if len(row) != self.young_keyframes:
                raise ValueError(
                    f"young_reliability[{k}] has {len(row)} ages, young_keyframes is "
                    f"{self.young_keyframes}"
                )
            if not all(0.0 <= r <= 1.0 for r in row):
                raise ValueError(f"young_reliability[{k}] holds a share outside [0, 1]")
        return self


class SegmentDecoder:
    """The decoder of :mod:`scene_graph.segments` over ``num_classes`` classes."""

    def __init__(self, decoding: SegmentDecoding, num_classes: int) -> None:
        if num_classes < 2:
            raise ValueError(f"a segment decoder needs at least 2 classes, got {num_classes}")
        self.decoding = decoding
        self.num_classes = num_classes
        self._settle = decoding.settle_keyframes
        self._young = decoding.young_keyframes
        self._aged = bool(self._settle or self._young)
        self._age = 2 * num_classes  # where segments age: fresh keyframes since one began
        self.state_size = 2 * num_classes + (1 if self._aged else 0) + HEADER
        reliability = np.asarray(decoding.young_reliability or np.zeros((num_classes, 0)))
        if reliability.shape != (num_classes, self._young):
            raise ValueError(
                f"young_reliability is {list(reliability.shape)}, the model has "
                f"{num_classes} classes and young_keyframes is {self._young}"
            )
        self._unreliable = reliability < (decoding.reliability_floor or 0.0)
        self._cost = np.float32(decoding.switch_cost)
        self._settle_cost = np.float32(decoding.settle_cost or 0)
        self._floor = np.float32(decoding.floor)
        self._margin = decoding.rule == "margin"

    def initial_state(self) -> np.ndarray:
        state = np.zeros(self.state_size, dtype=np.float32)
        state[-3:] = NONE  # no segment has ended
        return state

    def check_state(self, state: np.ndarray, where: str = "state", read: int | None = None) -> None:
        """``state`` is a decoder's state (that has read ``read`` keyframes, when given)."""
        if state.shape != (self.state_size,) or state.dtype != np.float32:
            raise ValueError(
                f"{where}: a segment decoder's state is float32 [{self.state_size}], "
                f"got {state.dtype} {list(state.shape)}"
            )
        if not np.all(np.isfinite(state)):
            raise ValueError(f"{where}: a segment decoder's state holds non-finite values")
        seen, current = state[-HEADER], state[-HEADER + 1]
        if seen < 0 or seen != np.floor(seen) or not 0 <= current < self.num_classes:
            raise ValueError(f"{where}: not a segment decoder's state (keyframes {seen:g})")
        if self._aged and not (
            state[self._age] >= 0 and state[self._age] == np.floor(state[self._age])
        ):
            raise ValueError(
                f"{where}: not a segment decoder's state (segment age {state[self._age]:g})"
            )
        if read is not None and seen != read:
            raise ValueError(
                f"{where}: its segment decoder has read {seen:g} keyframes, the sequence {read}"
            )

    def step(
        self,
        state: np.ndarray,
        probabilities: np.ndarray,
        fresh: bool = True,
        restart: bool = False,
    ) -> np.ndarray:
        """The state after one more keyframe whose probabilities are ``probabilities`` [K];
        ``fresh`` False: the keyframe repeated the one before (only counted); ``restart``:
        the keyframe begins a segment (the scene turned over, scene_graph/turnover.py), so
        every class starts from its evidence alone, as at the first keyframe."""
        k = self.num_classes
        p = np.asarray(probabilities, dtype=np.float32)
        if p.shape != (k,):
            raise ValueError(f"a segment decoder step needs [{k}] probabilities, got {p.shape}")
        out = state.copy()
        t = int(state[-HEADER])
        if not fresh and t > 0:
            out[-HEADER] = t + 1
            return out
        log_p = np.log(self._floor + (np.float32(1) - self._floor) * p)
        scores, entered = out[:k], out[k : 2 * k]
        if t == 0 or restart or self._margin:
            scores[:] = log_p - log_p.max()
            entered[:] = t
            best = int(np.argmax(scores))
            if self._margin and t > 0:
                now = int(state[-HEADER + 1])
                age = out[self._age] if self._aged else 0
                if not restart:
                    best = best if -scores[now] > self._lead_needed(age) else now  # best: 0
                if self._too_young(best, 0 if restart else age + 1):
                    best = now
        else:
            order = np.argsort(scores, kind="stable")
            other = np.full(k, scores[order[-1]], dtype=np.float32)
            other[order[-1]] = scores[order[-2]]  # the best score among the other classes
            switched = other - self._cost > scores
            scores[:] = log_p + np.where(switched, other - self._cost, scores)
            entered[switched] = t
            scores -= scores.max()
            best = int(np.argmax(scores))
        if self._aged:
            out[self._age] = 0 if t == 0 or restart else out[self._age] + 1
        header = out[-HEADER:]
        if t == 0:
            header[1], header[2] = best, 0
        elif best != int(header[1]):
            since = max(int(entered[best]), int(header[2]) + 1)
            header[3:6] = (header[1], header[2], since - 1)
            header[1], header[2] = best, since
        header[0] = t + 1
        return out

    def _lead_needed(self, age: float) -> np.float32:
        """The lead a new action needs at the next keyframe of a segment that has read
        ``age`` fresh keyframes since it began (settling, while fewer than its keyframes)."""
        return self._settle_cost if age < self._settle else self._cost

    def _too_young(self, action: int, age: float) -> bool:
        """Whether ``action`` may not take the answer at a keyframe of segment age ``age``:
        in held-out training demos it was right less often than ``reliability_floor`` where
        it led at that age (pushing, in a segment's first three keyframes: the hand moves an
        object before the action shows what for)."""
        return age < self._young and bool(self._unreliable[action, int(age)])

    def columns(self, state: np.ndarray) -> np.ndarray:
        """The answer as int64 [5] (``contract.SEGMENT_COLUMNS``): action, since, ended
        action, its start and end (-1 while no segment has ended)."""
        if state[-HEADER] == 0:
            raise ValueError("a segment decoder has read no keyframe yet")
        return state[-HEADER + 1 :].astype(np.int64)

    def decode(
        self,
        probabilities: np.ndarray,
        fresh: np.ndarray | None = None,
        restarts: np.ndarray | None = None,
    ) -> np.ndarray:
        """:meth:`columns` after each keyframe of [T, K] probabilities: int64 [T, 5];
        ``fresh`` [T] bool says which keyframes brought new evidence (default: all),
        ``restarts`` [T] which began a segment (default: none)."""
        t = len(probabilities)
        fresh = np.ones(t, dtype=bool) if fresh is None else fresh
        restarts = np.zeros(t, dtype=bool) if restarts is None else restarts
        for name, flags in (("fresh", fresh), ("restarts", restarts)):
            if len(flags) != t:
                raise ValueError(f"{name}: {len(flags)} flags for {t} keyframes' probabilities")
        if self._margin:
            return self._decode_margin(probabilities, fresh, restarts)
        state = self.initial_state()
        out = np.empty((t, HEADER - 1), dtype=np.int64)
        for i, row in enumerate(probabilities):
            state = self.step(state, row, bool(fresh[i]), bool(restarts[i]))
            out[i] = self.columns(state)
        return out

    def _decode_margin(
        self, probabilities: np.ndarray, fresh: np.ndarray, restarts: np.ndarray
    ) -> np.ndarray:
        """:meth:`decode` under the margin rule, each keyframe's scores found at once: what
        :meth:`step` folds, to the bit (its float32 operations, elementwise)."""
        p = np.asarray(probabilities, dtype=np.float32)
        if p.ndim != 2 or p.shape[1] != self.num_classes:
            raise ValueError(
                f"a segment decoder step needs [{self.num_classes}] probabilities, got {p.shape}"
            )
        log_p = np.log(self._floor + (np.float32(1) - self._floor) * p)
        scores = log_p - log_p.max(axis=1, keepdims=True)
        leaders = scores.argmax(axis=1)
        out = np.empty((len(p), HEADER - 1), dtype=np.int64)
        now, since, ended, age = -1, 0, (-1, -1, -1), 0
        for t in range(len(p)):
            if t == 0:
                now = int(leaders[0])
            elif fresh[t]:
                best = int(leaders[t])
                lead = self._lead_needed(age)
                new_age = 0 if restarts[t] else age + 1
                if (
                    best != now
                    and (restarts[t] or -scores[t, now] > lead)
                    and not self._too_young(best, new_age)
                ):
                    ended, now, since = (now, since, t - 1), best, t
                age = new_age
            out[t] = (now, since, *ended)
        return out
