"""The paper's windowed GNet (family ``gnet``): the last W keyframes are all it sees.

A sequence's state is only the last W − 1 keyframes; each step featurizes
them with the new one into one window and runs ``model.onnx`` on it.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

import onnxruntime as ort

from scene_graph import GraphArrays, InputSpec, Keyframe, Sequence, featurize_last_window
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


class WindowedPredictor:
    family = "gnet"
    keyframe_work = KEYFRAME_WORK
    max_keyframe_nodes: int | None = None
    joins_window_batch = True
    steps_read_keyframes = False
    segments: SegmentDecoder | None = None

    def __init__(
        self,
        session: ort.InferenceSession,
        spec: InputSpec,
        classes: dict[str, list[str]],
        chunk: int,
        where: str,
    ) -> None:
        self.session = session
        self.spec = spec
        self.classes = classes
        self.chunk = chunk
        self.where = where
        self._outputs = head_outputs(classes)

    def initial_state(self) -> SequenceState:
        return SequenceState()

    def prepare(self, state: SequenceState, keyframe: Keyframe) -> PreparedStep:
        return prepare_window(self.spec, state, keyframe)

    def predict_windows(self, graphs: SequenceOf[GraphArrays], check: bool = True) -> Probabilities:
        """Head → [B, C] of B single windows; ``check=False`` leaves the finite check to the caller
        (the micro-batcher fails only the requests whose rows are not finite)."""
        out = run_chunked(self.session, graphs, self._outputs, self.chunk)
        if check:
            check_finite(out, self.where)
        return {head: out[name] for head, name in zip(self.classes, self._outputs, strict=True)}

    def run(self, steps: SequenceOf[PreparedStep]) -> list[StepResult]:
        probabilities = self.predict_windows(step_graphs(steps, self.where))
        return [
            StepResult(
                probabilities={head: p[i] for head, p in probabilities.items()},
                state=next_state(self.spec, step, None),
            )
            for i, step in enumerate(steps)
        ]

    def predict_sequences(
        self, sequences: SequenceOf[Sequence], batch: bool = False
    ) -> Probabilities:
        graphs = []
        for i, sequence in enumerate(sequences):
            with naming_instance(i if batch else None):
                graphs.append(featurize_last_window(sequence, self.spec))
        return self.predict_windows(graphs)
