"""The parity gate: nothing is published unless every exported graph matches torch.

Each ONNX graph is run by onnxruntime beside the torch module it came from,
on the same inputs, in batches of other sizes than the export example (one
row alone, then ``batch_size`` rows): the largest absolute difference of
any output must stay within ``tolerance`` and the heads' argmax must agree
everywhere. A temporal model's step is checked on every step of every test
demo, twice: fed torch's own state (rows alone and 64 at a time, steps of
different demos side by side), and folded over each demo on its own
``state_out``, so that error that accumulates from step to step counts too.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort
import torch
from torch import nn

from scene_graph import GraphArrays, InputSpec, batch_graphs
from scene_graph import Sequence as SceneSequence
from scene_graph.contract import HEAD_OUTPUTS, STATE_INPUT, STATE_OUTPUT, GraphContract
from training.data.step_windows import step_windows
from training.export import StepGraph
from training.model.temporal import TemporalGNet

Feeds = dict[str, np.ndarray]


@dataclass(frozen=True)
class ParityReport:
    """How far one ONNX graph is from torch on the same inputs."""

    windows: int
    """Rows compared (windows, or steps of a temporal model)."""
    max_abs_diff: float
    argmax_agreement: float
    passed: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "windows": self.windows,
            "max_abs_diff": self.max_abs_diff,
            "argmax_agreement": self.argmax_agreement,
            "passed": self.passed,
        }


class ParityError(RuntimeError):
    """An exported graph disagrees with torch: it must not be published."""


def session_of(path: Path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def _torch_outputs(reference: nn.Module, feeds: Feeds, contract: GraphContract) -> list[np.ndarray]:
    with torch.inference_mode():
        out = reference(*(torch.from_numpy(feeds[n]) for n in contract.input_names))
    return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]


def compare(
    reference: nn.Module,
    session: ort.InferenceSession,
    contract: GraphContract,
    batches: Iterable[Feeds],
    tolerance: float = 1e-4,
) -> ParityReport:
    """Every output of ``session`` against ``reference`` on each batch of feeds."""
    reference.eval()
    heads = set(HEAD_OUTPUTS.values())
    worst, agree, total, rows = 0.0, 0, 0, 0
    for feeds in batches:
        expected = _torch_outputs(reference, feeds, contract)
        got = session.run(contract.output_names, feeds)
        for name, want, have in zip(contract.output_names, expected, got, strict=True):
            worst = max(worst, float(np.max(np.abs(want - have))))
            if name in heads:
                agree += int(np.sum(want.argmax(axis=1) == have.argmax(axis=1)))
                total += len(want)
        rows += len(feeds["graph_sizes"])
    agreement = agree / total if total else 1.0  # an encoder has no head to agree on
    return ParityReport(rows, worst, agreement, worst <= tolerance and agreement == 1.0)


def _batched(rows: Sequence[tuple[GraphArrays, Feeds]], batch_size: int) -> list[Feeds]:
    """Rows alone, then ``batch_size`` at a time: other counts and sizes than the example's."""
    chunks = [[row] for row in rows] if len(rows) <= 1 else [[rows[0]]]
    chunks += [list(rows[i : i + batch_size]) for i in range(1, len(rows), batch_size)]
    batches = []
    for chunk in chunks:
        feeds = batch_graphs([graph for graph, _ in chunk]).feeds()
        for name in chunk[0][1]:
            feeds[name] = np.concatenate([extra[name] for _, extra in chunk])
        batches.append(feeds)
    return batches


def check_graphs(
    reference: nn.Module,
    onnx_path: Path,
    contract: GraphContract,
    graphs: Sequence[GraphArrays],
    tolerance: float = 1e-4,
    batch_size: int = 64,
) -> ParityReport:
    """A windowed graph (``model.onnx`` of a GNet, or an ``encoder.onnx``) on every window."""
    batches = _batched([(g, {}) for g in graphs], batch_size)
    return compare(reference, session_of(onnx_path), contract, batches, tolerance)


def check_steps(
    model: TemporalGNet,
    onnx_path: Path,
    contract: GraphContract,
    demos: Sequence[SceneSequence],
    spec: InputSpec,
    tolerance: float = 1e-4,
    batch_size: int = 64,
) -> ParityReport:
    """A temporal step on every step of every demo (see the module docstring)."""
    (state_spec,) = contract.state
    reference = StepGraph(model).eval()
    session = session_of(onnx_path)
    names = contract.output_names
    rows: list[tuple[GraphArrays, Feeds]] = []
    folded_worst = 0.0
    for demo in demos:
        torch_state = ort_state = state_spec.initial_value()[np.newaxis]
        for graph in step_windows(demo.keyframes, spec):
            rows.append((graph, {STATE_INPUT: torch_state}))
            want = _torch_outputs(reference, {**graph.feeds(), STATE_INPUT: torch_state}, contract)
            have = session.run(names, {**graph.feeds(), STATE_INPUT: ort_state})
            folded_worst = max(
                folded_worst,
                *(float(np.max(np.abs(w - h))) for w, h in zip(want, have, strict=True)),
            )
            torch_state = want[names.index(STATE_OUTPUT)]
            ort_state = have[names.index(STATE_OUTPUT)]
    batched = compare(reference, session, contract, _batched(rows, batch_size), tolerance)
    worst = max(batched.max_abs_diff, folded_worst)
    return ParityReport(
        batched.windows, worst, batched.argmax_agreement, batched.passed and worst <= tolerance
    )
