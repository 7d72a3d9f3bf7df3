"""Training: seconds per epoch of the paper protocol and of the default recipe, in one run.

* ``--preset paper`` (batch 1, Adam 1e-6, 200 epochs): a few epochs are
  timed, each with its validation pass, and the median epoch is multiplied
  by 200 — training it to the end would take hours on this machine.
* the default recipe: one whole run (80 epochs), its wall time, its time to
  the best validation epoch (the checkpoint ``gnet train`` keeps), and its
  test window accuracy against the paper's.

Both run in this process one after the other with torch's default threads,
so the ratio is taken on one machine state. The 5-seed accuracies of
``results/maniac/results.json`` are quoted beside this run's single seed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import torch

from benchmarks.common import REPO, data_root, save, table
from training.evaluate import predict
from training.experiment import prepare_maniac
from training.paper import PAPER
from training.recipe import Recipe, recipe_for
from training.train import train


def timed_run(recipe: Recipe) -> tuple[Any, list[float], float]:
    """Train on MANIAC; per-epoch seconds (validation included) and the total."""
    data = prepare_maniac(data_root(), recipe)
    epochs: list[float] = []
    last = [time.perf_counter()]

    def on_epoch(_: dict[str, Any]) -> None:
        now = time.perf_counter()
        epochs.append(now - last[0])
        last[0] = now

    started = time.perf_counter()
    trained = train(
        recipe,
        data.spec,
        data.classes,
        data.windows["training"],
        data.windows["validation"],
        seed=0,
        heads=data.heads,
        progress=False,
        on_epoch=on_epoch,
    )
    total = time.perf_counter() - started
    test = predict(trained.model, data.windows["test"]).metrics(len(data.classes))
    return (trained, test), epochs, total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paper-epochs", type=int, default=3, help="paper epochs to time")
    args = parser.parse_args()
    paper_recipe = recipe_for("maniac", "paper")
    print(f"timing {args.paper_epochs} epochs of --preset paper …", flush=True)
    _, paper_epochs, _ = timed_run(paper_recipe.with_overrides(epochs=args.paper_epochs))
    paper_epoch = statistics.median(paper_epochs)
    paper_total = paper_epoch * paper_recipe.epochs

    default_recipe = recipe_for("maniac")
    print(f"training the default recipe ({default_recipe.epochs} epochs) …", flush=True)
    (trained, test), default_epochs, default_total = timed_run(default_recipe)
    accuracy = {head: 100 * m.window for head, m in test.items()}
    five_seeds = json.loads((REPO / "results/maniac/results.json").read_text())["test"]
    results: dict[str, Any] = {
        "torch_threads": torch.get_num_threads(),
        "paper": {
            "epochs_timed": paper_epochs,
            "seconds_per_epoch": paper_epoch,
            "epochs": paper_recipe.epochs,
            "projected_seconds": paper_total,
        },
        "default": {
            "epochs": default_recipe.epochs,
            "seconds_per_epoch": statistics.median(default_epochs),
            "wall_seconds": default_total,
            "seconds_to_best": trained.seconds_to_best,
            "best_epoch": trained.best_epoch,
            "test_window_accuracy": accuracy,
        },
        "default_over_paper_time": default_total / paper_total,
        "paper_test_window_accuracy": {
            h: PAPER["maniac"][h]["test"] for h in ("recognition", "prediction")
        },
        "five_seed_test_window_accuracy": {
            h: five_seeds[h]["mean"] for h in ("recognition", "prediction")
        },
    }
    rows = [
        [
            "paper (batch 1, 200 epochs)",
            f"{paper_epoch:.1f}",
            f"{paper_total:,.0f} (projected)",
            "",
            f"{PAPER['maniac']['recognition']['test']} / {PAPER['maniac']['prediction']['test']}",
        ],
        [
            f"default ({default_recipe.epochs} epochs)",
            f"{results['default']['seconds_per_epoch']:.2f}",
            f"{default_total:,.0f}",
            f"{trained.seconds_to_best:,.0f} (epoch {trained.best_epoch})",
            f"{accuracy['recognition']:.2f} / {accuracy['prediction']:.2f}",
        ],
    ]
    print(table(["recipe", "s/epoch", "total s", "s to best", "test acc. rec / pred (%)"], rows))
    print(f"default ÷ paper time: 1/{1 / results['default_over_paper_time']:.0f}")
    save("training", results)


if __name__ == "__main__":
    main()
