"""Running a trained model over windows: predictions, the three metrics, early prediction."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from scene_graph import InputSpec, batch_graphs, featurize_window
from training.batching import iterate_batches, to_tensors
from training.data.labelled import LabelledSequence
from training.data.step_windows import step_windows
from training.data.windows import Window
from training.demo_answers import HEADS, DemoAnswers, windowed_answers
from training.metrics import HeadMetrics, head_metrics
from training.model import GNet


@dataclass(frozen=True)
class Predictions:
    """Per window: probabilities of each head, targets, and the source sequence."""

    probabilities: dict[str, np.ndarray]  # head -> [num_windows, num_classes]
    targets: dict[str, np.ndarray]
    groups: np.ndarray
    loss: float  # mean NLL summed over heads

    def metrics(self, num_classes: int) -> dict[str, HeadMetrics]:
        return {
            head: head_metrics(self.targets[head], probs.argmax(axis=1), self.groups, num_classes)
            for head, probs in self.probabilities.items()
        }


@torch.inference_mode()
def predict(model: GNet, windows: Sequence[Window], batch_size: int = 256) -> Predictions:
    model.eval()
    outputs: dict[str, list[np.ndarray]] = {head: [] for head in HEADS}
    loss = 0.0
    for batch in iterate_batches(windows, batch_size):
        out = model(batch.x, batch.edge_index, batch.edge_type, batch.batch, batch.num_graphs)
        outputs["recognition"].append(out.recognition.exp().numpy())
        loss += float(
            torch.nn.functional.nll_loss(out.recognition, batch.recognition, reduction="sum")
        )
        if out.prediction is not None:
            outputs["prediction"].append(out.prediction.exp().numpy())
            loss += float(
                torch.nn.functional.nll_loss(out.prediction, batch.prediction, reduction="sum")
            )
    probabilities = {head: np.concatenate(parts) for head, parts in outputs.items() if parts}
    targets = {
        "recognition": np.array([w.recognition for w in windows]),
        "prediction": np.array([w.prediction for w in windows]),
    }
    return Predictions(
        probabilities=probabilities,
        targets={head: targets[head] for head in probabilities},
        groups=np.array([w.sequence_index for w in windows]),
        loss=loss / max(1, len(windows)),
    )


@torch.inference_mode()
def early_prediction(
    model: GNet,
    sequences: Sequence[LabelledSequence],
    spec: InputSpec,
    classes: list[str],
    horizon: int = 1,
    fractions: Sequence[float] = tuple(round(0.1 * i, 1) for i in range(1, 11)),
) -> dict[str, list[dict[str, float]]]:
    """Accuracy of each head over sequences after observing a fraction of each.

    After ``f`` of a sequence of ``K`` keyframes, ``ceil(f·K)`` have been seen,
    and the model gets what a live client would send: the latest ``W`` of them
    (fewer at the very start, merged as given).
    """
    model.eval()
    class_index = {name: i for i, name in enumerate(classes)}
    curves: dict[str, list[dict[str, float]]] = {head: [] for head in HEADS}
    for fraction in fractions:
        graphs, truth_r, truth_p = [], [], []
        for labelled in sequences:
            keyframes = labelled.sequence.keyframes
            seen = max(1, math.ceil(fraction * len(keyframes) - 1e-9))
            start = max(0, seen - spec.window)
            graphs.append(featurize_window(keyframes[start:seen], spec, first_index=start))
            truth_r.append(class_index[labelled.labels[seen - 1]])
            truth_p.append(
                class_index[labelled.labels[min(seen - 1 + horizon, len(keyframes) - 1)]]
            )
        x, edge_index, edge_type, batch, num_graphs = to_tensors(batch_graphs(graphs))
        out = model(x, edge_index, edge_type, batch, num_graphs)
        heads = {"recognition": (out.recognition, truth_r), "prediction": (out.prediction, truth_p)}
        for head, (logp, truth) in heads.items():
            if logp is None:
                continue
            accuracy = float(np.mean(logp.argmax(dim=1).numpy() == np.array(truth)))
            curves[head].append({"fraction": float(fraction), "accuracy": accuracy})
    return {head: curve for head, curve in curves.items() if curve}


@torch.inference_mode()
def gnet_probabilities(
    model: GNet, demos: Sequence[LabelledSequence], spec: InputSpec
) -> list[dict[str, np.ndarray]]:
    """Per demo, ``{head: [K, C]}``: GNet on the newest window at every keyframe."""
    model.eval()
    out = []
    for demo in demos:
        graphs = step_windows(demo.sequence.keyframes, spec)
        x, edge_index, edge_type, batch, num_graphs = to_tensors(batch_graphs(graphs))
        result = model(x, edge_index, edge_type, batch, num_graphs)
        heads = {"recognition": result.recognition, "prediction": result.prediction}
        out.append({h: v.exp().numpy() for h, v in heads.items() if v is not None})
    return out


def gnet_demo_answers(
    model: GNet, demos: Sequence[LabelledSequence], spec: InputSpec, classes: list[str]
) -> list[DemoAnswers]:
    """GNet's answers on whole demos: its windows, and its majority vote after each fraction.

    The model is run on the newest window at every keyframe; see
    :func:`training.demo_answers.windowed_answers` for what is read from that.
    """
    return [
        windowed_answers(
            demo.name,
            classes.index(demo.label),
            {h: p.argmax(axis=1) for h, p in probabilities.items()},
            spec.window,
            len(classes),
        )
        for demo, probabilities in zip(demos, gnet_probabilities(model, demos, spec), strict=True)
    ]
