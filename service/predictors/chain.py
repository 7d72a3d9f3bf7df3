"""The event-chain model (family ``chain``): trees over the event counters of the prefix.

A sequence's state is the featurization's own (the spec's
:func:`~scene_graph.segment_chain.chain_featurizer`: the chain, or the chains beside
a segment chain; one float32 vector of fixed size), carried in
:attr:`SequenceState.tensor` and so in the state token like a temporal model's.
``prepare`` folds the new keyframe into it on the caller's thread (a bad keyframe fails
alone there); ``run`` reads the features of many sequences' states in one pass and makes
one onnxruntime call for them.
``predict_sequences`` folds the same update over each whole sequence, so
``/predict`` equals the stream's last answer.

A model whose spec has ``segments`` answers in segments (:mod:`scene_graph.segments`):
the decoder's state follows the featurization's in the same tensor, ``run`` folds
each step's recognition probabilities into it (a new segment where the segment chain
restarted), and every answer carries
:data:`~scene_graph.contract.SEGMENT_OUTPUT` beside the heads. ``predict_sequences``
then reads the heads after every keyframe (the decoder needs each one), in one
onnxruntime call per chunk of rows, and decodes each sequence's rows.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

import numpy as np
import onnxruntime as ort

from scene_graph import Keyframe, Sequence
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import CHAIN_INPUT, SEGMENT_OUTPUT
from scene_graph.segment_chain import chain_featurizer
from scene_graph.segments import SegmentDecoder
from service.predictors.base import (
    CHAIN_KEYFRAME_WORK,
    PreparedStep,
    Probabilities,
    SequenceState,
    StepResult,
    check_finite,
    head_outputs,
    naming_instance,
)

READ_TOGETHER = 64
"""States read in one pass by ``predict_sequences`` (a state is tens of kB)."""


class ChainPredictor:
    family = "chain"
    keyframe_work = CHAIN_KEYFRAME_WORK
    joins_window_batch = False
    steps_read_keyframes = True

    def __init__(
        self,
        session: ort.InferenceSession,
        spec: ChainSpec,
        classes: dict[str, list[str]],
        chunk: int,
        where: str,
    ) -> None:
        self.session = session
        self.spec = spec
        self.classes = classes
        self.chunk = chunk
        self.where = where
        self.featurizer = chain_featurizer(spec)
        self.max_keyframe_nodes: int | None = spec.max_tracks  # a track a node, a slot a track
        self._outputs = head_outputs(classes)
        self.segments = (
            SegmentDecoder(spec.segments, len(classes["recognition"]))
            if spec.segments is not None
            else None
        )
        self._split = self.featurizer.state_size

    def initial_state(self) -> SequenceState:
        tensor = self.featurizer.initial_state()
        if self.segments is not None:
            tensor = np.concatenate([tensor, self.segments.initial_state()])
        return SequenceState(tensor=tensor)

    def prepare(self, state: SequenceState, keyframe: Keyframe) -> PreparedStep:
        if state.tensor is None:
            raise ValueError(f"{self.where}: a chain model's step needs its state")
        chain, decoder = state.tensor[: self._split], state.tensor[self._split :]
        self.featurizer.check_state(chain, f"{self.where} state")
        if self.segments is not None:
            self.segments.check_state(decoder, f"{self.where} state", read=state.steps)
        after = self.featurizer.step(chain, keyframe)
        if self.segments is not None:
            after = np.concatenate([after, decoder])  # the decoder steps in run()
        return PreparedStep(graph=None, window=(), before=state, after=after)

    def predict_features(self, features: np.ndarray) -> Probabilities:
        """Head → [B, C] of B feature rows, ``chunk`` rows per onnxruntime call."""
        if len(features) <= self.chunk:  # one call: a stream's step, most often
            arrays = self.session.run(self._outputs, {CHAIN_INPUT: features})
            out = {name: np.asarray(a) for name, a in zip(self._outputs, arrays, strict=True)}
        else:
            parts = [
                self.session.run(self._outputs, {CHAIN_INPUT: features[i : i + self.chunk]})
                for i in range(0, len(features), self.chunk)
            ]
            out = {
                name: np.concatenate([np.asarray(p[k]) for p in parts])
                for k, name in enumerate(self._outputs)
            }
        check_finite(out, self.where)
        return {head: out[name] for head, name in zip(self.classes, self._outputs, strict=True)}

    def run(self, steps: SequenceOf[PreparedStep]) -> list[StepResult]:
        states = [step.after[: self._split] for step in steps if step.after is not None]
        if len(states) != len(steps):
            raise ValueError(f"{self.where}: a chain step without its state")
        # The features of every step's state read in one pass (each row as the state alone
        # gives it), here in the batch rather than one by one on each caller's thread.
        features = self.featurizer.features_many(np.stack(states))
        probabilities = self.predict_features(features)
        results = []
        for i, step in enumerate(steps):
            answer = {head: p[i] for head, p in probabilities.items()}
            after = step.after
            if after is None:
                raise ValueError(f"{self.where}: a chain step without its state")
            if self.segments is not None:
                fresh, restart = self._moved(step.before, after)
                decoder = self.segments.step(
                    after[self._split :], answer["recognition"], fresh, restart
                )
                # prepare()'s own array; a batch refused as non-finite (run_steps reruns it
                # step by step) is refused in predict_features, before any is written.
                after[self._split :] = decoder
                answer[SEGMENT_OUTPUT] = self.segments.columns(decoder)
            state = SequenceState(tensor=after, steps=step.before.steps + 1)
            results.append(StepResult(probabilities=answer, state=state))
        return results

    def predict_sequences(
        self, sequences: SequenceOf[Sequence], batch: bool = False
    ) -> Probabilities:
        if self.segments is None:
            return self.predict_features(self._features(sequences, batch, every=False)[0])
        # The decoder needs the recognition head after every keyframe of each sequence.
        rows, ends, steps, restarts = self._features(sequences, batch, every=True)
        every = self.predict_features(rows)
        out = {head: p[[end - 1 for end in ends]] for head, p in every.items()}
        starts = [0, *ends[:-1]]
        out[SEGMENT_OUTPUT] = np.stack(
            [
                self.segments.decode(
                    every["recognition"][start:end],
                    np.diff(steps[start:end], prepend=0) > 0,
                    restarts[start:end],
                )[-1]
                for start, end in zip(starts, ends, strict=True)
            ]
        )
        return out

    def _moved(self, before: SequenceState, after: np.ndarray) -> tuple[bool, bool]:
        """Whether the keyframe moved the chain (a repeated keyframe reads but moves
        nothing, and brings the decoder no new evidence), and whether it restarted the
        segment chain (a new segment for the decoder)."""
        if before.tensor is None:
            raise ValueError(f"{self.where}: a chain step without its state")
        was, now = before.tensor[None, : self._split], after[None, : self._split]
        fresh = self.featurizer.steps_of(now)[0] != self.featurizer.steps_of(was)[0]
        return bool(fresh), bool(self.featurizer.restarted(now)[0])

    def _features(
        self, sequences: SequenceOf[Sequence], batch: bool, every: bool
    ) -> tuple[np.ndarray, list[int], np.ndarray, np.ndarray]:
        """The features after each sequence's last keyframe, or after ``every`` keyframe,
        as rows [N, F], where each sequence's rows end, how many keyframes had moved each
        row's chain [N] and whether its last keyframe restarted the segment chain [N]: the
        states are folded, then read :data:`READ_TOGETHER` or so at a time (each row as the
        state alone gives it)."""
        rows: list[np.ndarray] = []
        steps: list[np.ndarray] = []
        restarts: list[np.ndarray] = []
        ends: list[int] = []
        states: list[np.ndarray] = []
        for i, sequence in enumerate(sequences):
            with naming_instance(i if batch else None):
                state = self.featurizer.initial_state()
                for keyframe in sequence.keyframes:
                    state = self.featurizer.step(state, keyframe)
                    if every:
                        states.append(state)
            if not every:
                states.append(state)
            ends.append(sum(map(len, rows)) + len(states))
            if len(states) >= READ_TOGETHER:
                rows.append(self._read(np.stack(states), steps, restarts))
                states = []
        if states:
            rows.append(self._read(np.stack(states), steps, restarts))
        return np.concatenate(rows), ends, np.concatenate(steps), np.concatenate(restarts)

    def _read(
        self, states: np.ndarray, steps: list[np.ndarray], restarts: list[np.ndarray]
    ) -> np.ndarray:
        steps.append(self.featurizer.steps_of(states))
        restarts.append(self.featurizer.restarted(states))
        return self.featurizer.features_many(states)
