"""Where the scene turns over: the rule that restarts a segment chain.

A manipulation action works on its own objects. Where one action ends and the
next begins, the tracks turn over: objects the last action used leave the
scene graph and the next action's objects enter it, all at one keyframe. On
the chained streams of ``gnet cv`` (training/streams/) a keyframe where at
least one track is new, at least one has gone and at least three have come or
gone together marks 84 % of the boundaries of ``carried`` streams and all of
``cut`` ones, and 0.1 % of the other keyframes (the folds' validation
streams). A real recording that keeps every object in view marks no boundary
this way; the decoder (scene_graph/segments.py) still finds those.

A keyframe where at least four tracks came, or four went, with none the other
way (``min_one_way``), marks half of the ``carried`` boundaries the first rule
misses (the next demo's objects were all in the last one's view, or it has
fewer), and none of the 14,000 other keyframes of the validation streams nor a
keyframe inside any of the 96 demos of a fold's training and validation sets.

With no hand in the keyframe (``min_handless``), a track that comes while another
goes, or two that come, mark two thirds of what is left: nothing brought them in
(MANIAC's demos begin and end with the hand out of view), and no other keyframe of
the validation streams nor any inside the 96 demos shows either.

``new`` counts the tracks a chain did not hold before the keyframe (a chain that
lets a track go after ``forget_after`` absent keyframes holds the recent ones),
``gone`` the tracks seen at the keyframe before and absent now.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from scene_graph.chain_layout import COLUMN


class Turnover(BaseModel):
    """The rule (``ChainSpec.segment_chain``): a boundary where at least ``min_new`` tracks
    are new, at least ``min_gone`` have gone, and at least ``min_changed`` did either; or,
    with ``min_one_way``, where at least that many came, or that many went; or, with
    ``min_handless`` and no hand in the keyframe, where that many came or went, one or
    more of them new."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_new: int = Field(default=1, ge=1, description="Tracks that must be new.")
    min_gone: int = Field(default=1, ge=1, description="Tracks that must have gone.")
    min_changed: int = Field(default=3, ge=2, description="New and gone tracks together, at least.")
    min_one_way: int | None = Field(
        default=None,
        ge=2,
        description="Tracks that came, or that went, enough alone (None: never alone).",
    )
    min_handless: int | None = Field(
        default=None,
        ge=2,
        description="With no hand in the keyframe: tracks that came or went, one of them "
        "new, enough (None: a hand changes nothing).",
    )

    def holds(self, before: np.ndarray, after: np.ndarray, hand_seen: bool = True) -> bool:
        """Whether the tracks turned over between two chains' slots [K, len(SLOT)]."""
        return self.counts_hold(*changed_tracks(before, after), hand_seen)

    def counts_hold(self, new: int, gone: int, hand_seen: bool = True) -> bool:
        """Whether ``new`` tracks that came and ``gone`` that went turn the scene over, in a
        keyframe with a hand in it or (``hand_seen`` False) without."""
        if new >= self.min_new and gone >= self.min_gone and new + gone >= self.min_changed:
            return True
        if self.min_one_way is not None and max(new, gone) >= self.min_one_way:
            return True
        handless = self.min_handless
        return handless is not None and not hand_seen and new >= 1 and new + gone >= handless

    @property
    def reads_hands(self) -> bool:
        return self.min_handless is not None

    def both_ways_only(self) -> Turnover:
        """The rule without its one-way and hand-less parts."""
        return self.model_copy(update={"min_one_way": None, "min_handless": None})


def changed_tracks(before: np.ndarray, after: np.ndarray) -> tuple[int, int]:
    """(new, gone) between a chain's slots before and after one keyframe."""
    held = (before[:, COLUMN["used"]] > 0) & (
        (before[:, COLUMN["id_hi"]] == after[:, COLUMN["id_hi"]])
        & (before[:, COLUMN["id_lo"]] == after[:, COLUMN["id_lo"]])
    )
    was_alive = before[:, COLUMN["alive"]] > 0
    alive = after[:, COLUMN["alive"]] > 0
    new = int(np.sum(alive & ~held))
    gone = int(np.sum(was_alive & ~(alive & held)))
    return new, gone
