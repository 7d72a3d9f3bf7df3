"""What every predictor shares: the state a sequence carries, a prepared step, its result.

A predictor is how one model family turns keyframes into both heads'
probabilities. It has two ways in, and they agree by construction:

* :meth:`Predictor.predict_sequences`, stateless: the answer after the last
  keyframe of each sequence (what ``POST /v1/models/{name}/predict`` runs);
* :meth:`Predictor.prepare` then :meth:`Predictor.run`, one keyframe at a
  time with a :class:`SequenceState` carried from one to the next (what a
  stream runs). ``prepare`` featurizes and validates on the caller's thread,
  so a bad keyframe fails alone and leaves its sequence's state untouched;
  ``run`` takes the prepared steps of many sequences and makes one batched
  onnxruntime call (in chunks).

The answer at keyframe t of a stream equals ``predict_sequences`` on the
prefix ending at t: both featurize the same newest window, and a stateful
family folds the same step over the same keyframes.
"""

from __future__ import annotations

from collections.abc import Iterator
from collections.abc import Sequence as SequenceOf
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import onnxruntime as ort

from scene_graph import (
    FeaturizationError,
    GraphArrays,
    InputSpec,
    Keyframe,
    Sequence,
    batch_graphs,
    featurize_window,
)
from scene_graph.chain_spec import ChainSpec
from scene_graph.contract import HEAD_OUTPUTS
from scene_graph.segments import SegmentDecoder
from service import failures

Probabilities = dict[str, np.ndarray]
"""Head → probabilities, [B, C] for a batch or [C] for one step; a model answering in
segments adds :data:`~scene_graph.contract.SEGMENT_OUTPUT` → int64 [B, 5] or [5]."""


# The model gave NaN or infinity: nothing it said may be returned. The domain error
# itself, so every transport maps it as it maps the others (service/failures.py).
NonFiniteOutput = failures.NonFiniteOutput


KEYFRAME_WORK = 1  # what reading one keyframe costs beyond its nodes and edges
CHAIN_KEYFRAME_WORK = 8  # a chain step: featurization and one tree row, whatever its nodes


@dataclass(frozen=True, eq=False)
class SequenceState:
    """What a live sequence carries from one keyframe to the next."""

    keyframes: tuple[Keyframe, ...] = ()
    """The last W − 1 keyframes read (oldest first): the next window's context."""
    tensor: np.ndarray | None = field(default=None, repr=False)
    """The model's own state [S] float32 after the last keyframe (None for a windowed model)."""
    steps: int = 0
    """Keyframes read so far."""


@dataclass(frozen=True, eq=False)
class PreparedStep:
    """One new keyframe of one sequence, featurized and ready to run."""

    graph: GraphArrays | None
    """The newest window: the last W keyframes, this one last (graph families)."""
    window: tuple[Keyframe, ...]
    before: SequenceState
    after: np.ndarray | None = field(default=None, repr=False)
    """The featurization's state after this keyframe (family ``chain``)."""


def step_graphs(steps: SequenceOf[PreparedStep], where: str) -> list[GraphArrays]:
    """The windows of steps of a graph family."""
    graphs = [step.graph for step in steps if step.graph is not None]
    if len(graphs) != len(steps):
        raise ValueError(f"{where}: a step without a window")
    return graphs


@dataclass(frozen=True, eq=False)
class StepResult:
    probabilities: Probabilities
    """Head → [C]."""
    state: SequenceState
    """The state after this keyframe."""


class Predictor(Protocol):
    """The interface of every family (see the module docstring)."""

    family: str
    # What the family can do, declared here so that nothing outside the factory
    # (service/predictors/__init__.py) tests a family's name:
    keyframe_work: int
    """Work units one keyframe costs beyond its nodes and edges (the cost limits)."""
    max_keyframe_nodes: int | None
    """The most nodes (tracks) one keyframe may hold, None for no bound of the family's
    own: a larger keyframe is refused before its body is parsed."""
    joins_window_batch: bool
    """A single window's answer is one row of a stateless graph call: concurrent
    windows (``/predict``, v2 infer) meet in the micro-batcher."""
    steps_read_keyframes: bool
    """A v2 sequence step sends the keyframe (the server featurizes), not its tensors."""
    segments: SegmentDecoder | None
    """The model answers in segments: every answer carries ``SEGMENT_OUTPUT``."""
    classes: dict[str, list[str]]

    @property
    def spec(self) -> InputSpec | ChainSpec: ...

    def initial_state(self) -> SequenceState: ...

    def prepare(self, state: SequenceState, keyframe: Keyframe) -> PreparedStep: ...

    def run(self, steps: SequenceOf[PreparedStep]) -> list[StepResult]: ...

    def predict_sequences(
        self, sequences: SequenceOf[Sequence], batch: bool = False
    ) -> Probabilities: ...


def prepare_window(spec: InputSpec, state: SequenceState, keyframe: Keyframe) -> PreparedStep:
    """Featurize the window that ends with ``keyframe`` (it is keyframe ``state.steps``)."""
    window = (*state.keyframes, keyframe)[-spec.window :]
    graph = featurize_window(window, spec, first_index=state.steps + 1 - len(window))
    return PreparedStep(graph=graph, window=window, before=state)


def next_state(spec: InputSpec, step: PreparedStep, tensor: np.ndarray | None) -> SequenceState:
    context = step.window[max(0, len(step.window) - (spec.window - 1)) :]
    return SequenceState(keyframes=context, tensor=tensor, steps=step.before.steps + 1)


@contextmanager
def naming_instance(index: int | None) -> Iterator[None]:
    """Featurization errors inside name the batch instance they are in (``instances[i].…``)."""
    try:
        yield
    except FeaturizationError as error:
        if index is None:
            raise
        raise FeaturizationError(
            f"instances[{index}].{error.field}", error.message, error.allowed
        ) from error


def check_finite(arrays: dict[str, np.ndarray], where: str) -> None:
    """The one output check: every probability (and state) finite, or nothing is returned."""
    if not all(np.all(np.isfinite(a)) for a in arrays.values()):
        raise NonFiniteOutput(f"{where} gave non-finite output")


def run_chunked(
    session: ort.InferenceSession,
    graphs: SequenceOf[GraphArrays],
    outputs: list[str],
    chunk: int,
    extra: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """``outputs`` [B, …] of B graphs, ``chunk`` graphs per onnxruntime call.

    ``extra`` holds per-graph inputs beside the graph arrays (a state [B, S]),
    sliced with their graphs. One call per chunk rather than one for all:
    onnxruntime's scatter-add costs more per window in a larger call (64
    windows: 39 ms in one call, 24 ms in four of 16, the same bits;
    benchmarks/README.md).
    """
    parts: list[list[np.ndarray]] = []
    for start in range(0, len(graphs), chunk):
        feeds = batch_graphs(list(graphs[start : start + chunk])).feeds()
        for name, array in (extra or {}).items():
            feeds[name] = array[start : start + chunk]
        parts.append([np.asarray(a) for a in session.run(outputs, feeds)])
    return {name: np.concatenate([p[i] for p in parts]) for i, name in enumerate(outputs)}


def head_outputs(classes: dict[str, list[str]]) -> list[str]:
    return [HEAD_OUTPUTS[head] for head in classes]
