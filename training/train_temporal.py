"""Train the temporal GNet on whole demos: a loss at every keyframe of every demo.

1. seed everything; build :class:`~training.model.temporal.TemporalGNet` from
   the recipe and the data's spec;
2. for each epoch: the training demos in shuffled batches of whole demos, Adam
   on the mean over demos of the mean NLL over each demo's keyframes (both
   heads), so a long demo weighs as much as a short one;
3. score the validation demos after each epoch and keep the best epoch's weights.

The validation score is the mean over heads of step-level class-balanced
accuracy and demo accuracy (the answer after the last keyframe): the two
figures the model is judged by. Ties go to the lower validation loss.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from scene_graph import InputSpec
from training.data.step_windows import StepSequence, collate_sequences, make_step_sequences
from training.demo_answers import HEADS
from training.fitting import BestEpoch, optimiser
from training.metrics import balanced_accuracy
from training.model.temporal import TemporalConfig, TemporalGNet
from training.perturb import add_spurious_object, resample_keyframes
from training.train import seed_everything


@dataclass(frozen=True)
class TemporalRecipe:
    epochs: int = 40
    batch_size: int = 8  # demos per step
    lr: float = 3e-3
    weight_decay: float = 1e-4
    position_features: bool = True
    relation_changes: bool = True
    node_positions: bool = False  # node [x, y, z] relative to the window's mean
    horizon: int = 1
    # Augmentation, drawn afresh for every training demo in every epoch:
    augment_drop: float = 0.0  # each keyframe dropped with this probability
    augment_repeat: float = 0.0  # each keyframe repeated with this probability
    augment_spurious: float = 0.0  # probability of a spurious object in every keyframe
    select: str = "score"  # keep the epoch of the best validation score, or "loss": lowest loss
    model: dict[str, Any] = field(default_factory=dict)  # TemporalConfig overrides

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_overrides(self, **changes: Any) -> TemporalRecipe:
        return replace(self, **{k: v for k, v in changes.items() if v is not None})


# The recipe `gnet train --model temporal` and `gnet cv` use (chosen on the folds'
# validation demos; see the README's training section).
TEMPORAL_DEFAULT = TemporalRecipe(model={"members": 3})


@dataclass
class TrainedTemporal:
    model: TemporalGNet
    config: TemporalConfig
    spec: InputSpec
    classes: list[str]
    recipe: TemporalRecipe
    seed: int
    history: list[dict[str, Any]]
    best_epoch: int
    seconds: float


@torch.inference_mode()
def predict_steps(
    model: TemporalGNet, sequences: Sequence[StepSequence], batch_size: int = 32
) -> list[dict[str, np.ndarray]]:
    """Per sequence, ``{head: [K, C] probabilities after each keyframe}``."""
    model.eval()
    out: list[dict[str, np.ndarray]] = []
    for start in range(0, len(sequences), batch_size):
        chunk = sequences[start : start + batch_size]
        batch = collate_sequences(chunk)
        logps = model.forward_sequences(
            batch.x, batch.edge_index, batch.edge_type, batch.graph_sizes, batch.lengths
        )
        probs = [p.exp().numpy() for p in logps]
        offsets = np.cumsum([0] + [len(s) for s in chunk])
        for i in range(len(chunk)):
            out.append({h: probs[k][offsets[i] : offsets[i + 1]] for k, h in enumerate(HEADS)})
    return out


def sequence_score(
    sequences: Sequence[StepSequence], probabilities: Sequence[dict[str, np.ndarray]], classes: int
) -> tuple[float, dict[str, float]]:
    """The selection score and its parts (step-balanced and demo accuracy per head)."""
    parts: dict[str, float] = {}
    for head in HEADS:
        truth = np.concatenate([getattr(s, head) for s in sequences])
        predicted = np.concatenate([p[head].argmax(axis=1) for p in probabilities])
        parts[f"{head}_window_balanced"] = balanced_accuracy(truth, predicted, classes)
        parts[f"{head}_demo"] = float(
            np.mean(
                [
                    p[head][-1].argmax() == s.label
                    for s, p in zip(sequences, probabilities, strict=True)
                ]
            )
        )
    return float(np.mean(list(parts.values()))), parts


def _loss(model: TemporalGNet, sequences: Sequence[StepSequence]) -> torch.Tensor:
    batch = collate_sequences(sequences)
    weight = batch.step_weight / len(sequences)
    members = model.member_sequences(
        batch.x, batch.edge_index, batch.edge_type, batch.graph_sizes, batch.lengths
    )
    # Each member its own loss: an ensemble of independently trained networks.
    loss = torch.zeros(())
    for recognition, prediction in members:
        loss = loss + (F.nll_loss(recognition, batch.recognition, reduction="none") * weight).sum()
        loss = loss + (F.nll_loss(prediction, batch.prediction, reduction="none") * weight).sum()
    return loss / len(members)


def _augmented(
    recipe: TemporalRecipe,
    spec: InputSpec,
    classes: list[str],
    sequences: Sequence[StepSequence],
    rng: np.random.Generator,
) -> list[StepSequence]:
    if not (recipe.augment_drop or recipe.augment_repeat or recipe.augment_spurious):
        return list(sequences)
    out = []
    for sequence in sequences:
        demo = sequence.source
        if demo is None:
            raise ValueError(f"{sequence.name}: augmentation needs the source sequence")
        demo = resample_keyframes(demo, rng, recipe.augment_drop, recipe.augment_repeat)
        if rng.random() < recipe.augment_spurious:
            demo = add_spurious_object(demo, rng, spec.object_labels, spec.relations[0])
        out += make_step_sequences([demo], spec, classes, recipe.horizon)
    return out


def build_temporal(recipe: TemporalRecipe, spec: InputSpec, classes: list[str]) -> TemporalGNet:
    config = TemporalConfig(
        in_channels=spec.num_node_features,
        num_recognition_classes=len(classes),
        num_prediction_classes=len(classes),
        num_edge_types=spec.num_edge_types,
        **recipe.model,
    )
    return TemporalGNet(config)


def train_temporal(
    recipe: TemporalRecipe,
    spec: InputSpec,
    classes: list[str],
    train_sequences: Sequence[StepSequence],
    val_sequences: Sequence[StepSequence],
    seed: int,
    progress: bool = True,
) -> TrainedTemporal:
    """Train one temporal model and return it at its best validation epoch."""
    rng = seed_everything(seed)
    model = build_temporal(recipe, spec, classes)
    steps = recipe.epochs * -(-len(train_sequences) // recipe.batch_size)
    optimizer, scheduler = optimiser(model, recipe.lr, recipe.weight_decay, max(1, steps))
    assert scheduler is not None
    history: list[dict[str, Any]] = []
    if recipe.select not in ("score", "loss"):
        raise ValueError(f"select must be 'score' or 'loss', got {recipe.select!r}")
    best = BestEpoch((-float("inf"), -float("inf")), model)
    started = time.perf_counter()
    epochs = tqdm(range(recipe.epochs), desc="train", unit="epoch", disable=not progress)
    for epoch in epochs:
        model.train()
        order = rng.permutation(len(train_sequences))
        total = 0.0
        for first in range(0, len(order), recipe.batch_size):
            chosen = _augmented(
                recipe,
                spec,
                classes,
                [train_sequences[i] for i in order[first : first + recipe.batch_size]],
                rng,
            )
            loss = _loss(model, chosen)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            total += loss.item() * len(chosen)
        model.eval()
        with torch.inference_mode():
            val_loss = float(_loss(model, val_sequences))
        score, parts = sequence_score(
            val_sequences, predict_steps(model, val_sequences), len(classes)
        )
        record = {
            "epoch": epoch,
            "train_loss": total / len(train_sequences),
            "val_loss": val_loss,
            "val_score": score,
            "seconds": time.perf_counter() - started,
            **{f"val_{k}": v for k, v in parts.items()},
        }
        history.append(record)
        key = (-val_loss, score) if recipe.select == "loss" else (score, -val_loss)
        best.offer(key, epoch, model)
        epochs.set_postfix(loss=f"{record['train_loss']:.3f}", val=f"{score:.3f}", best=best.epoch)
    best.restore(model)
    return TrainedTemporal(
        model,
        model.config,
        spec,
        list(classes),
        recipe,
        seed,
        history,
        best.epoch,
        time.perf_counter() - started,
    )
