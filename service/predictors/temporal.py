"""A sequence model (family ``temporal``): ``model.onnx`` is one step over a state.

Step t reads the newest window (keyframes t − W + 1 … t, featurized as for
GNet) and the state after keyframe t − 1, and gives both heads and the state
after t (the manifest's ``state`` entry names the tensors; the state starts
at zeros). The state is fixed-size, so a sequence of any length costs the
same per keyframe, and steps of different sequences batch together.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

import numpy as np
import onnxruntime as ort

from scene_graph import InputSpec, Keyframe, Sequence
from scene_graph.contract import StateSpec
from scene_graph.segments import SegmentDecoder
from service.predictors.base import (
    KEYFRAME_WORK,
    PreparedStep,
    Probabilities,
    SequenceState,
    StepResult,
    check_finite,
    head_outputs,
    naming_instance,
    next_state,
    prepare_window,
    run_chunked,
    step_graphs,
)


class TemporalPredictor:
    family = "temporal"
    keyframe_work = KEYFRAME_WORK
    max_keyframe_nodes: int | None = None
    joins_window_batch = False
    steps_read_keyframes = False
    segments: SegmentDecoder | None = None

    def __init__(
        self,
        session: ort.InferenceSession,
        spec: InputSpec,
        classes: dict[str, list[str]],
        state: StateSpec,
        chunk: int,
        where: str,
    ) -> None:
        self.session = session
        self.spec = spec
        self.classes = classes
        self.state_spec = state
        self.chunk = chunk
        self.where = where
        self._outputs = [*head_outputs(classes), state.output]

    def initial_state(self) -> SequenceState:
        return SequenceState(tensor=self.state_spec.initial_value())

    def prepare(self, state: SequenceState, keyframe: Keyframe) -> PreparedStep:
        if state.tensor is None or state.tensor.shape != tuple(self.state_spec.shape):
            shape = None if state.tensor is None else state.tensor.shape
            raise ValueError(
                f"{self.where}: a state of shape {shape}, expected {self.state_spec.shape}"
            )
        return prepare_window(self.spec, state, keyframe)

    def run(self, steps: SequenceOf[PreparedStep]) -> list[StepResult]:
        states = np.stack([step.before.tensor for step in steps if step.before.tensor is not None])
        if len(states) != len(steps):
            raise ValueError(f"{self.where}: every step of a temporal model needs a state")
        out = run_chunked(
            self.session,
            step_graphs(steps, self.where),
            self._outputs,
            self.chunk,
            extra={self.state_spec.input: states.astype(np.float32, copy=False)},
        )
        check_finite(out, self.where)
        heads = list(zip(self.classes, self._outputs, strict=False))
        new_states = out[self.state_spec.output]
        return [
            StepResult(
                probabilities={head: out[name][i] for head, name in heads},
                state=next_state(self.spec, step, new_states[i]),
            )
            for i, step in enumerate(steps)
        ]

    def predict_sequences(
        self, sequences: SequenceOf[Sequence], batch: bool = False
    ) -> Probabilities:
        """The step folded over every keyframe, the sequences side by side (one call per t)."""
        states = [self.initial_state() for _ in sequences]
        last: list[StepResult | None] = [None] * len(sequences)
        for t in range(max(len(s.keyframes) for s in sequences)):
            live = [i for i, s in enumerate(sequences) if t < len(s.keyframes)]
            steps = []
            for i in live:
                with naming_instance(i if batch else None):
                    steps.append(self.prepare(states[i], sequences[i].keyframes[t]))
            for i, result in zip(live, self.run(steps), strict=True):
                states[i], last[i] = result.state, result
        return {
            head: np.stack([r.probabilities[head] for r in last if r is not None])
            for head in self.classes
        }
