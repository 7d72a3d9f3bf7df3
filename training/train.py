"""Train GNet: read top to bottom.

1. seed everything, so a seed gives the same run twice;
2. build the network from the recipe and the data's spec;
3. for each epoch: one shuffled pass of Adam over the training windows
   (L = L_R + L_P, optionally + β·KL), then score the validation split;
4. keep the weights of the epoch with the best validation score.

The validation score is the mean, over heads, of window accuracy and
class-balanced accuracy: window accuracy alone is dominated by the long demos
and jumps by whole demos on 24 of them. Ties (frequent on MSRC-9's 22
validation graphs) go to the epoch with the lower validation loss.
"""

from __future__ import annotations

import copy
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from scene_graph import InputSpec
from training.batching import iterate_batches
from training.data.windows import Window
from training.evaluate import predict
from training.fitting import BestEpoch, optimiser
from training.model import GNet, GNetConfig
from training.model.gnet import kl_divergence
from training.recipe import Recipe


@dataclass
class TrainedModel:
    model: GNet
    config: GNetConfig
    spec: InputSpec
    classes: list[str]
    recipe: Recipe
    seed: int
    history: list[dict[str, Any]]
    best_epoch: int
    seconds: float
    seconds_to_best: float


def seed_everything(seed: int) -> np.random.Generator:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True)
    return np.random.default_rng(seed)


def build_model(recipe: Recipe, spec: InputSpec, classes: list[str], heads: int) -> GNet:
    config = GNetConfig(
        in_channels=spec.num_node_features,
        num_recognition_classes=len(classes),
        num_prediction_classes=len(classes) if heads == 2 else 0,
        num_edge_types=spec.num_edge_types if recipe.typed_edges else 1,
        **recipe.model,
    )
    return GNet(config)


def sample_weights(windows: Sequence[Window], mode: str, head: str) -> torch.Tensor:
    """Per-window loss weights, mean 1.

    ``class``: inverse frequency of the head's target class, so every class
    weighs the same. ``demo``: inverse window count of the source sequence, so
    every training demo weighs the same (and, with equally many demos per
    class, every class too) however long it is. ``none``: all 1.
    """
    if mode == "none":
        return torch.ones(len(windows))
    if mode == "class":
        keys = np.array([getattr(w, head) for w in windows])
    elif mode == "demo":
        keys = np.array([w.sequence_index for w in windows])
    else:
        raise ValueError(f"unknown weighting {mode!r}; choose none, class or demo")
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    weights = 1.0 / counts[inverse]
    return torch.tensor(weights / weights.mean(), dtype=torch.float32)


def weighted_nll(
    log_probs: torch.Tensor, target: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    return (F.nll_loss(log_probs, target, reduction="none") * weight).sum() / weight.sum()


@torch.no_grad()
def update_ema(average: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    """``average ← decay · average + (1 − decay) · model``, parameters and buffers alike."""
    for mine, theirs in zip(
        average.state_dict().values(), model.state_dict().values(), strict=True
    ):
        if mine.dtype.is_floating_point:
            mine.mul_(decay).add_(theirs, alpha=1 - decay)
        else:
            mine.copy_(theirs)


def validation_score(metrics: dict[str, Any]) -> float:
    return float(np.mean([(m.window + m.balanced) / 2 for m in metrics.values()]))


def train(
    recipe: Recipe,
    spec: InputSpec,
    classes: list[str],
    train_windows: Sequence[Window],
    val_windows: Sequence[Window],
    seed: int,
    heads: int = 2,
    progress: bool = True,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
) -> TrainedModel:
    """Train one model and return it at its best validation epoch."""
    rng = seed_everything(seed)
    model = build_model(recipe, spec, classes, heads)
    steps_per_epoch = -(-len(train_windows) // recipe.batch_size)
    cosine = recipe.lr_schedule == "cosine"
    optimizer, scheduler = optimiser(
        model, recipe.lr, recipe.weight_decay, recipe.epochs * steps_per_epoch if cosine else None
    )
    weights = {
        head: sample_weights(train_windows, recipe.weighting, head)
        for head in ("recognition", "prediction")
    }

    # With ema_decay > 0 the weights that are scored and kept are an exponential
    # moving average of the trained ones: it damps the epoch-to-epoch jitter
    # that a 24-demo validation split otherwise turns into a lottery.
    scored = copy.deepcopy(model) if recipe.ema_decay else model
    history: list[dict[str, Any]] = []
    best = BestEpoch((-1.0, 0.0), model)
    started = time.perf_counter()
    seconds_to_best = 0.0
    epochs = tqdm(range(recipe.epochs), desc="train", unit="epoch", disable=not progress)
    for epoch in epochs:
        model.train()
        total, count = 0.0, 0
        for batch in iterate_batches(train_windows, recipe.batch_size, rng):
            edge_index, edge_type = batch.edge_index, batch.edge_type
            if recipe.edge_dropout:
                keep = torch.rand(edge_type.numel()) >= recipe.edge_dropout
                edge_index, edge_type = edge_index[:, keep], edge_type[keep]
            out = model(batch.x, edge_index, edge_type, batch.batch, batch.num_graphs)
            loss = weighted_nll(
                out.recognition, batch.recognition, weights["recognition"][batch.index]
            )
            if out.prediction is not None:
                loss = loss + weighted_nll(
                    out.prediction, batch.prediction, weights["prediction"][batch.index]
                )
            if recipe.kl_weight:
                loss = loss + recipe.kl_weight * kl_divergence(out.mu, out.logstd)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            if scheduler is not None:
                scheduler.step()
            if recipe.ema_decay:
                update_ema(scored, model, recipe.ema_decay)
            total += loss.item() * batch.num_graphs
            count += batch.num_graphs

        val = predict(scored, val_windows)
        val_metrics = val.metrics(len(classes))
        score = validation_score(val_metrics)
        record = {
            "epoch": epoch,
            "train_loss": total / count,
            "val_loss": val.loss,
            "val_score": score,
            "seconds": time.perf_counter() - started,
            **{
                f"val_{h}_{k}": getattr(m, k)
                for h, m in val_metrics.items()
                for k in ("window", "balanced", "demo")
            },
        }
        history.append(record)
        # On a small validation split scores tie often; the lower loss breaks the tie.
        if best.offer((score, -val.loss), epoch, scored):
            seconds_to_best = record["seconds"]
        epochs.set_postfix(loss=f"{record['train_loss']:.3f}", val=f"{score:.3f}", best=best.epoch)
        if on_epoch is not None:
            on_epoch(record)

    best.restore(model)
    return TrainedModel(
        model=model,
        config=model.config,
        spec=spec,
        classes=list(classes),
        recipe=recipe,
        seed=seed,
        history=history,
        best_epoch=best.epoch,
        seconds=time.perf_counter() - started,
        seconds_to_best=seconds_to_best,
    )
