"""The segment chain: the evidence of the current segment, beside a stream's fading chains.

A chain that fades (``decay`` < 1) lets a finished action go, but it forgets
the start of a long one too; a chain that counts from the sequence's start
(the ``chain`` model, right on 89 % of single demos) keeps answering the first
action of a stream. :class:`SegmentChainFeaturizer` steps both: the fading
chains of its spec, and a plain chain over the same keyframes that restarts
where the scene's tracks turn over (:mod:`scene_graph.turnover`, read off the
fading chain's slots). Its features are the fading chains', then the segment
chain's (``segment.*``), then the keyframes the segment chain has moved on
(``segment.keyframes``). A single demo is one segment: its segment chain is
the whole demo's.

The state is the fading chains' state followed by the segment chain's, one row
of their layout, so it has a fixed size, and a restart is a decision on the
keyframe alone: training folds exactly what the service folds. The three rows
are stepped in one pass over the keyframe (:mod:`scene_graph.chain_update`):
the segment row holds its tracks in the fading chains' slots and measures in the
sequence's scale, so it reads as a fresh plain chain from the restart would but
for the order of float sums and, where a restart falls inside one demo, the scale
(the demo's, not the segment's: 3 MANIAC demos).
"""

from __future__ import annotations

import numpy as np

from scene_graph.chain import ChainFeaturizer, StateFolding
from scene_graph.chain_spec import ChainSpec
from scene_graph.schema import Keyframe
from scene_graph.turnover import Turnover


class SegmentChainFeaturizer(StateFolding):
    """The state, its update and the features of a spec with a ``segment_chain``."""

    def __init__(self, spec: ChainSpec) -> None:
        if spec.segment_chain is None:
            raise ValueError("a segment chain featurizer needs a spec with segment_chain")
        self.spec = spec
        self.rule: Turnover = spec.segment_chain
        self.stream = ChainFeaturizer(spec.model_copy(update={"segment_chain": None}))
        plain = {"decay": 1.0, "context_decay": None, "forget_after": None, "segments": None}
        self.segment = ChainFeaturizer(spec.model_copy(update={**plain, "segment_chain": None}))
        if self.segment.state_size != self.stream.own_size:
            raise RuntimeError("the segment chain's layout is not the fading chains'")
        self._split = self.stream.state_size
        self.state_size = self._split + self.segment.state_size
        self.stream_features = self.stream.num_features
        self.feature_names = [
            *self.stream.feature_names,
            *(f"segment.{name}" for name in self.segment.feature_names),
            "segment.keyframes",
        ]
        self.num_features = len(self.feature_names)

    def initial_state(self) -> np.ndarray:
        return np.concatenate([self.stream.initial_state(), self.segment.initial_state()])

    def step(self, state: np.ndarray, keyframe: Keyframe) -> np.ndarray:
        """The state after ``keyframe`` (a new array); the segment chain restarts first where
        the keyframe turns the tracks over. The segment chain is a row of the fading chains'
        layout, stepped with them in one pass (``scene_graph/chain_update.py``)."""
        self.check_state(state)
        rows = state.reshape(self.stream.chains + 1, self.stream.own_size)
        return self.stream._step_chains(rows, keyframe, self.rule).reshape(-1)

    def _read_states(self, states: np.ndarray) -> np.ndarray:
        # Every chain row, the segment chain's with the fading ones', read in one pass: a
        # state is its rows end to end, so the states are the rows as they lie (no copy).
        n, rows, own = len(states), self.stream.chains + 1, self.stream.own_size
        read = self.stream.read_rows(states.reshape(n * rows, own)).reshape(n, rows, -1)
        length = self.segment.steps_of(states[:, self._split :]).astype(np.float32)[:, None]
        return np.concatenate(
            [read[:, :-1].reshape(n, self.stream_features), read[:, -1], length], axis=1
        )

    def steps_of(self, states: np.ndarray) -> np.ndarray:
        return self.stream.steps_of(states[:, : self._split])

    def fresh(self, states: np.ndarray) -> np.ndarray:
        return self.stream.fresh(states[:, : self._split])

    def restarted(self, states: np.ndarray) -> np.ndarray:
        """Whether each state's last keyframe restarted the segment chain, bool [N] (the first
        keyframe of a sequence starts it, which is no restart)."""
        segment = self.segment.steps_of(states[:, self._split :])
        return (segment == 1) & (self.steps_of(states) > 1)


Featurizer = ChainFeaturizer | SegmentChainFeaturizer


def chain_featurizer(spec: ChainSpec) -> Featurizer:
    """The featurizer of a chain model's spec."""
    return ChainFeaturizer(spec) if spec.segment_chain is None else SegmentChainFeaturizer(spec)
