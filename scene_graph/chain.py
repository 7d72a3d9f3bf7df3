"""Event-chain featurization (family ``chain``): a fixed-size state folded over keyframes.

After the enriched semantic event chains of Ziaeetabar, Aksoy, Wörgötter and
Tamosiunaite (RAS 2018), a manipulation is read as the events between the
*roles* of the objects in it, not between their classes:

* **roles**: ``hand`` and ``tool`` by class (:class:`ChainSpec`); the
  ``manipulated`` object is the other object that a hand or tool has touched
  in most keyframes (ties to the earliest touched, then the first seen, then
  the class: never the order of a keyframe's lists); its ``support`` the
  object that has touched the manipulated one most (ties likewise); every
  other object is ``other``. Roles are read from the counters whenever the
  features are (:mod:`scene_graph.chain_readout`), so they always describe
  the whole prefix seen so far;
* **relations** of every pair of tracks at every keyframe: each spatial
  relation of the spec (touching …); and, where both carry a position, the
  vertical relation (above, level, below; image ``y`` points down), near or
  far, and the change since the previous keyframe (closing, apart, moving
  together, static). Positions are the nodes' ``x, y`` divided by one scale
  per sequence, the RMS spread about their centroid in the first keyframe
  with two positioned nodes, so pixels and metres, and any rescaling or
  shift, give the same relations;
* **features**, summed over the track pairs of each role pair: relation
  onsets and offsets, keyframes in contact, contact at the pair's first
  keyframe and at the sequence's, the pairs in contact now, transitions of
  each geometric relation and the pairs in each state now; per role: tracks,
  tracks alive, births, deaths, tracks first seen after the first keyframe,
  tracks gone, and where its objects went (mean net ``dx, dy`` and path, in
  units of the scale); and, when the spec names object classes, the classes
  present per role and touch onsets and offsets per class pair.

The state is one float32 vector (:attr:`ChainFeaturizer.state_size`, laid out
by :mod:`scene_graph.chain_layout`): per track slot its id, class, presence,
first and last position and path; per slot pair the last relations and the
counters. It keeps positions as float32, so an origin far outside the scene
costs digits. :meth:`ChainFeaturizer.step` updates it in
O(pairs) per keyframe; a context chain is a second row of the same layout,
stepped with the first (the two differ only in how fast their counters fade),
and read with it as one batch. A keyframe equal to the previous one changes
nothing, so a keyframe sent twice is an event of nothing.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

import numpy as np

from scene_graph.chain_layout import (
    DECAYED_PAIR,
    DISTANCE,
    HEADER,
    MOTION,
    RELATION_STATES,
    SLOT,
    UNKNOWN,
    VERTICAL,
    Layout,
    transitions,
)
from scene_graph.chain_readout import ChainReadout
from scene_graph.chain_spec import ROLES, ChainSpec
from scene_graph.chain_update import DECAYED_PAIR_RUNS, ChainUpdate
from scene_graph.schema import Keyframe

__all__ = ["DISTANCE", "MOTION", "UNKNOWN", "VERTICAL", "ChainFeaturizer", "StateFolding"]


class StateFolding:
    """What a featurizer of one fixed-size float32 state derives from its own
    ``initial_state``, ``step`` and ``_read_states``: the checks of a state and of many, one
    state's features, and a sequence's states and features, folded keyframe by keyframe."""

    state_size: int
    num_features: int

    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def step(self, state: np.ndarray, keyframe: Keyframe) -> np.ndarray:
        raise NotImplementedError

    def _read_states(self, states: np.ndarray) -> np.ndarray:
        """The features [N, F] of N states already checked."""
        raise NotImplementedError

    def check_state(self, state: np.ndarray, where: str = "state") -> None:
        if state.shape != (self.state_size,) or state.dtype != np.float32:
            raise ValueError(
                f"{where}: a {state.dtype} state of shape {state.shape}, expected "
                f"float32 [{self.state_size}]"
            )

    def features(self, state: np.ndarray) -> np.ndarray:
        """The feature vector [F] float32 of the prefix the state has read."""
        self.check_state(state)
        return self.features_many(state[None])[0]

    def features_many(self, states: np.ndarray) -> np.ndarray:
        """The features [N, F] of N states [N, state_size], read in one pass; each row is
        what :meth:`features` gives for that state alone."""
        if states.ndim != 2 or states.shape[1] != self.state_size or states.dtype != np.float32:
            raise ValueError(
                f"states: {states.dtype} of shape {states.shape}, expected "
                f"float32 [N, {self.state_size}]"
            )
        return self._read_states(states)

    def sequence_states(self, keyframes: SequenceOf[Keyframe]) -> np.ndarray:
        """The state after each keyframe, [T, state_size] float32."""
        state = self.initial_state()
        states = []
        for keyframe in keyframes:
            state = self.step(state, keyframe)
            states.append(state)
        if not states:
            return np.zeros((0, self.state_size), dtype=np.float32)
        return np.stack(states)

    def sequence_features(self, keyframes: SequenceOf[Keyframe]) -> np.ndarray:
        """The features after each keyframe, [T, F] float32."""
        states = self.sequence_states(keyframes)
        if not len(states):
            return np.zeros((0, self.num_features), dtype=np.float32)
        return self.features_many(states)


class ChainFeaturizer(StateFolding, ChainUpdate, ChainReadout):
    """The state, its update, and the features read from it, for one :class:`ChainSpec`."""

    state_size: int

    def __init__(self, spec: ChainSpec) -> None:
        self.spec = spec
        k = spec.max_tracks
        r = len(spec.relations)
        self._pairs = np.triu_indices(k, 1)
        p = len(self._pairs[0])
        self._pair_of = np.full((k, k), -1, dtype=np.int64)
        self._pair_of[self._pairs] = np.arange(p)
        self._pair_of[self._pairs[1], self._pairs[0]] = np.arange(p)
        self._class = {label: i for i, label in enumerate(spec.object_labels)}
        self._relation = {name: i for i, name in enumerate(spec.relations)}
        self._null = set(spec.null_relations)
        hand = [self._class[label] for label in spec.hand_labels]
        tool = [self._class[label] for label in spec.tool_labels]
        self._fixed_role = np.full(len(spec.object_labels) + 1, -1, dtype=np.int64)
        self._fixed_role[hand] = ROLES.index("hand")
        self._fixed_role[tool] = ROLES.index("tool")
        self._layout = Layout(
            [
                ("header", (len(HEADER),)),
                ("slots", (k, len(SLOT))),
                ("contact", (r, p)),  # in contact at the last keyframe both were seen
                ("onsets", (r, p)),
                ("offsets", (r, p)),
                ("in_contact", (r, p)),  # keyframes in contact
                ("initial", (r, p)),  # in contact at the pair's first keyframe together
                ("at_start", (r, p)),  # in contact at the sequence's first keyframe
                ("met", (p,)),  # the pair has been seen together
                ("first_touch", (p,)),  # 1 + step of the first contact of any relation
                ("vertical", (p,)),  # last known state (index of VERTICAL), or UNKNOWN
                ("distance", (p,)),
                ("motion", (p,)),
                ("vertical_moves", (len(transitions(VERTICAL)), p)),
                ("distance_moves", (len(transitions(DISTANCE)), p)),
                ("motion_moves", (len(transitions(MOTION)), p)),
            ]
        )
        runs = [self._layout.run_of(first, last) for first, last in DECAYED_PAIR_RUNS]
        if [name for run in runs for name in run] != list(DECAYED_PAIR):
            raise RuntimeError(f"the fading runs {runs} are not the counters {DECAYED_PAIR}")
        self._own_size = self._layout.size
        self._context: ChainFeaturizer | None = (
            None
            if spec.context_decay is None
            else ChainFeaturizer(
                spec.model_copy(update={"decay": spec.context_decay, "context_decay": None})
            )
        )
        context_size = 0 if self._context is None else int(self._context.state_size)
        decays = [spec.decay] + ([] if spec.context_decay is None else [spec.context_decay])
        self._decays = np.array(decays, dtype=np.float32)  # one per chain the state holds
        self._fading = np.flatnonzero(self._decays < 1)
        self.state_size = self._own_size + context_size
        self._role_pairs = [(a, b) for a in range(len(ROLES)) for b in range(a, len(ROLES))]
        self._role_pair_index = np.zeros((len(ROLES), len(ROLES)), dtype=np.int64)
        for i, (a, b) in enumerate(self._role_pairs):
            self._role_pair_index[a, b] = self._role_pair_index[b, a] = i
        c = len(spec.object_labels)
        self._class_pairs = [(a, b) for a in range(c) for b in range(a, c)]
        self._class_pair_index = np.zeros((c, c), dtype=np.int64)
        for i, (a, b) in enumerate(self._class_pairs):
            self._class_pair_index[a, b] = self._class_pair_index[b, a] = i
        self.feature_names = self._names()
        if self._context is not None:
            self.feature_names += [f"context.{n}" for n in self._context.feature_names]
        self.num_features = len(self.feature_names)
        self._initial_row = self.initial_state()[: self._own_size]

    # -- the state ---------------------------------------------------------------------

    def initial_state(self) -> np.ndarray:
        state = np.zeros(self._own_size, dtype=np.float32)
        views = self._layout.views(state)
        for name in RELATION_STATES:
            views[name][:] = UNKNOWN
        views["slots"][:, SLOT.index("cls")] = UNKNOWN
        if self._context is not None:
            return np.concatenate([state, self._context.initial_state()])
        return state

    def step(self, state: np.ndarray, keyframe: Keyframe) -> np.ndarray:
        """The state after ``keyframe`` (a new array); FeaturizationError for a bad keyframe."""
        self.check_state(state)
        chains = state.reshape(len(self._decays), self._own_size)
        return self._step_chains(chains, keyframe).reshape(-1)

    def _read_states(self, states: np.ndarray) -> np.ndarray:
        # The chains read as one batch (their layouts are one; only their fading differs).
        chains = len(self._decays)
        rows = self._features(states.reshape(len(states) * chains, self._own_size))
        return rows.reshape(len(states), self.num_features)

    @property
    def own_size(self) -> int:
        """The size of one chain's row (the state holds one per chain)."""
        return self._own_size

    @property
    def chains(self) -> int:
        """The chains the state holds: 1, or 2 with a context chain."""
        return len(self._decays)

    def read_rows(self, rows: np.ndarray) -> np.ndarray:
        """The features [M, own features] of M chain rows [M, own_size], each row read as
        alone, whatever chain of whatever state of this layout it is (reading does not
        depend on how a chain fades)."""
        return self._features(rows)

    def steps_of(self, states: np.ndarray) -> np.ndarray:
        """How many keyframes moved the chain, int64 [N], of states [N, state_size]: a
        keyframe that repeats the one before is read but moves nothing."""
        header = self._layout.field(states[:, : self._own_size], "header")
        return header[:, HEADER.index("steps")].astype(np.int64)

    def fresh(self, states: np.ndarray) -> np.ndarray:
        """Which keyframes of one sequence moved the chain, bool [T], of its states
        [T, state_size] after each keyframe."""
        steps = self.steps_of(states)
        return np.diff(steps, prepend=0) > 0

    def restarted(self, states: np.ndarray) -> np.ndarray:
        """No keyframe restarts a chain without a segment chain (``segment_chain.py``)."""
        return np.zeros(len(states), dtype=bool)

    def slots_of(self, state: np.ndarray) -> np.ndarray:
        """The tracks' slots [max_tracks, len(SLOT)] of a state (its first chain's)."""
        return self._layout.field(state[: self._own_size], "slots")
