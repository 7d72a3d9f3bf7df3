"""The report folder of one training run: metrics.json, plots, and a table against the paper."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display on servers and CI
import matplotlib.pyplot as plt
import numpy as np

from training.evaluate import Predictions
from training.paper import PAPER
from training.train import TrainedModel


def plot_learning_curves(history: list[dict[str, Any]], path: Path) -> None:
    epochs = [h["epoch"] for h in history]
    fig, (loss_ax, acc_ax) = plt.subplots(1, 2, figsize=(11, 4))
    loss_ax.plot(epochs, [h["train_loss"] for h in history], label="train")
    loss_ax.plot(epochs, [h["val_loss"] for h in history], label="validation")
    loss_ax.set(xlabel="epoch", ylabel="NLL (sum over heads)", title="Loss")
    loss_ax.legend()
    for key in sorted(k for k in history[0] if k.startswith("val_") and k.count("_") == 2):
        acc_ax.plot(epochs, [h[key] for h in history], label=key.removeprefix("val_"))
    acc_ax.plot(epochs, [h["val_score"] for h in history], "k--", label="selection score")
    acc_ax.set(xlabel="epoch", ylabel="accuracy", title="Validation", ylim=(0, 1.02))
    acc_ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_confusion(matrix: np.ndarray, classes: list[str], title: str, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    rows = matrix.sum(axis=1, keepdims=True)
    ax.imshow(matrix / np.maximum(rows, 1), cmap="Blues", vmin=0, vmax=1)
    for (i, j), count in np.ndenumerate(matrix):
        if count:
            ax.text(j, i, str(count), ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(classes)), classes, fontsize=8)
    ax.set(xlabel="predicted", ylabel="true", title=title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_early(curves: dict[str, list[dict[str, float]]], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for head, curve in curves.items():
        ax.plot(
            [100 * p["fraction"] for p in curve],
            [100 * p["accuracy"] for p in curve],
            marker="o",
            label=head,
        )
    ax.set(
        xlabel="% of the demo observed",
        ylabel="test demos right (%)",
        ylim=(0, 102),
        title="Early prediction (MANIAC test)",
    )
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _markdown(dataset: str, metrics: dict[str, Any]) -> str:
    paper = PAPER.get(dataset, {})  # a folder dataset has no published figures
    lines = [
        f"# GNet on {dataset}: seed {metrics['seed']}, best epoch {metrics['best_epoch']}",
        "",
        f"Trained in {metrics['seconds']:.1f} s ({metrics['seconds_to_best']:.1f} s to the best "
        "validation epoch).",
        "",
        "| head | split | window acc. | class-balanced | demo (majority) | paper (window) |",
        "|---|---|---|---|---|---|",
    ]
    for split, heads in metrics["splits"].items():
        for head, m in heads.items():
            key = "val" if split == "validation" else split
            published = paper.get(head, {}).get(key)
            cell = f"{published:.2f}" if published is not None else "—"
            lines.append(
                f"| {head} | {split} | {100 * m['window']:.2f} | {100 * m['balanced']:.2f} | "
                f"{100 * m['demo']:.2f} | {cell} |"
            )
    if metrics.get("early_prediction"):
        lines += ["", "Early prediction, test demos right (%) after observing a fraction:", ""]
        curves = metrics["early_prediction"]
        fractions = [p["fraction"] for p in next(iter(curves.values()))]
        lines.append("| head | " + " | ".join(f"{int(100 * f)} %" for f in fractions) + " |")
        lines.append("|---" * (len(fractions) + 1) + "|")
        for head, curve in curves.items():
            cells = " | ".join(f"{100 * p['accuracy']:.0f}" for p in curve)
            lines.append(f"| {head} | {cells} |")
    return "\n".join(lines) + "\n"


def write_report(
    out: Path,
    dataset: str,
    trained: TrainedModel,
    predictions: dict[str, Predictions],
    early: dict[str, list[dict[str, float]]] | None = None,
    extra: dict[str, dict[str, dict[str, Any]]] | None = None,
) -> dict[str, Any]:
    """Write the report folder and return what went into ``metrics.json``.

    ``extra[split][head]`` (the demo-level figures) joins each split and head's entry.
    """
    out.mkdir(parents=True, exist_ok=True)
    classes = trained.classes
    splits = {
        split: {
            head: {**m.to_dict(), **(extra or {}).get(split, {}).get(head, {})}
            for head, m in p.metrics(len(classes)).items()
        }
        for split, p in predictions.items()
    }
    metrics = {
        "dataset": dataset,
        "seed": trained.seed,
        "classes": classes,
        "recipe": trained.recipe.to_dict(),
        "model": trained.config.to_dict(),
        "spec": trained.spec.model_dump(),
        "best_epoch": trained.best_epoch,
        "seconds": trained.seconds,
        "seconds_to_best": trained.seconds_to_best,
        "splits": splits,
        "early_prediction": early or {},
        "paper": PAPER.get(dataset, {}),
        "history": trained.history,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "report.md").write_text(_markdown(dataset, metrics))
    plot_learning_curves(trained.history, out / "learning_curves.png")
    for split, heads in splits.items():
        for head, m in heads.items():
            plot_confusion(
                np.array(m["confusion"]),
                classes,
                f"{head}, {split}",
                out / f"confusion_{split}_{head}.png",
            )
    if early:
        _plot_early(early, out / "early_prediction.png")
    return metrics
