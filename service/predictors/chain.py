"""The event-chain model (family ``chain``): trees over the event counters of the prefix.

A sequence's state is the featurization's own (:class:`scene_graph.chain.ChainFeaturizer`,
one float32 vector of fixed size), carried in :attr:`SequenceState.tensor` and so
in the state token like a temporal model's. ``prepare`` folds the new keyframe
into it and reads the features on the caller's thread; ``run`` makes one
onnxruntime call for the features of many sequences. ``predict_sequences``
folds the same update over each whole sequence, so ``/predict`` equals the
stream's last answer.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

import numpy as np
import onnxruntime as ort

from scene_graph import Keyframe, Sequence
from scene_graph.chain import ChainFeaturizer
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import CHAIN_INPUT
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
        self.featurizer = ChainFeaturizer(spec)
        self._outputs = head_outputs(classes)

    def initial_state(self) -> SequenceState:
        return SequenceState(tensor=self.featurizer.initial_state())

    def prepare(self, state: SequenceState, keyframe: Keyframe) -> PreparedStep:
        if state.tensor is None:
            raise ValueError(f"{self.where}: a chain model's step needs its state")
        self.featurizer.check_state(state.tensor, f"{self.where} state")
        after = self.featurizer.step(state.tensor, keyframe)
        features = self.featurizer.features(after)
        return PreparedStep(graph=None, window=(), before=state, features=features, after=after)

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
        rows = [step.features for step in steps if step.features is not None]
        if len(rows) != len(steps):
            raise ValueError(f"{self.where}: a chain step without features")
        probabilities = self.predict_features(np.stack(rows).astype(np.float32, copy=False))
        return [
            StepResult(
                probabilities={head: p[i] for head, p in probabilities.items()},
                state=SequenceState(tensor=step.after, steps=step.before.steps + 1),
            )
            for i, step in enumerate(steps)
        ]

    def predict_sequences(
        self, sequences: SequenceOf[Sequence], batch: bool = False
    ) -> Probabilities:
        rows = []
        for i, sequence in enumerate(sequences):
            with naming_instance(i if batch else None):
                state = self.featurizer.initial_state()
                for keyframe in sequence.keyframes:
                    state = self.featurizer.step(state, keyframe)
            rows.append(self.featurizer.features(state))
        return self.predict_features(np.stack(rows))
