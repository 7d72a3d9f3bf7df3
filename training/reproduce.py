"""``gnet reproduce``: the paper's tables, over several seeds, with a WL baseline beside them.

For every seed one model is trained and evaluated; the figures are then
summarised as mean and sample standard deviation over seeds. The
Weisfeiler-Lehman subtree kernel + SVM baseline is run on exactly the same
splits. For MSRC-9, whose paper protocol (one random 8/1/1 split) has only 22
test graphs, stratified k-fold cross-validation is run too, once per seed.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from training.baselines.wl import wl_svm
from training.data.dataset import Dataset, maniac_dataset
from training.data.msrc9 import load_msrc9, msrc9_split
from training.experiment import (
    Prepared,
    msrc9_folds,
    prepare_dataset,
    prepare_msrc9,
    run,
)
from training.families.chain import CHAIN_DEFAULT, train_chain
from training.families.chain_model import ChainRecipe
from training.metrics import head_metrics
from training.paper import PAPER
from training.recipe import Recipe, recipe_for
from training.results_table import results_markdown
from training.temporal_experiment import run_temporal_training
from training.train_temporal import TEMPORAL_DEFAULT, TemporalRecipe

EVAL_SPLITS = {"val": "validation", "test": "test"}
FIGURES = ("window", "balanced", "demo")


def summary(values: Sequence[float]) -> dict[str, Any]:
    """Mean, sample standard deviation (0 for one value) and the values, in %."""
    runs = [100 * float(v) for v in values]
    std = float(np.std(runs, ddof=1)) if len(runs) > 1 else 0.0
    return {"mean": float(np.mean(runs)), "std": std, "runs": runs}


def _head_summary(per_run: list[dict[str, float]]) -> dict[str, Any]:
    """``{mean, std, runs}`` of window accuracy, with ``balanced`` and ``demo`` beside it."""
    out = summary([r["window"] for r in per_run])
    for figure in ("balanced", "demo"):
        out[figure] = summary([r[figure] for r in per_run])
    return out


def _wl_figures(data: Prepared, seed: int) -> dict[str, dict[str, dict[str, float]]]:
    """The WL baseline's three figures on the validation and test splits (one head)."""
    train = data.windows["training"]
    evaluated = data.windows["validation"] + data.windows["test"]
    result = wl_svm(
        [w.graph for w in train],
        np.array([w.recognition for w in train]),
        [w.graph for w in evaluated],
        seed=seed,
    )
    cut = len(data.windows["validation"])
    figures = {}
    for key, split in EVAL_SPLITS.items():
        windows = data.windows[split]
        predicted = result.predicted[:cut] if key == "val" else result.predicted[cut:]
        m = head_metrics(
            np.array([w.recognition for w in windows]),
            predicted,
            np.array([w.sequence_index for w in windows]),
            len(data.classes),
        )
        figures[key] = {"recognition": {"window": m.window, "balanced": m.balanced, "demo": m.demo}}
    return figures


def _gnet_figures(metrics: dict[str, Any]) -> dict[str, dict[str, dict[str, float]]]:
    """``{val|test: {head: {window, balanced, demo}}}`` of one run."""
    return {
        key: {head: {f: m[f] for f in FIGURES} for head, m in metrics["splits"][split].items()}
        for key, split in EVAL_SPLITS.items()
    }


def _tabulate(runs: list[dict[str, dict[str, dict[str, float]]]]) -> dict[str, Any]:
    return {
        key: {head: _head_summary([r[key][head] for r in runs]) for head in runs[0][key]}
        for key in EVAL_SPLITS
    }


def reproduce(
    dataset: str,
    seeds: list[int],
    out: Path,
    preset: str = "default",
    data_root: Path | None = None,
    folds: int = 10,
    progress: bool = True,
    recipe: Recipe | None = None,
    temporal_recipe: TemporalRecipe | None = None,
    chain_recipe: ChainRecipe | None = None,
    source: Dataset | None = None,
) -> dict[str, Any]:
    """Run the reproduction and write ``out/results.json`` and ``out/results.md``.

    ``recipe`` replaces the preset's (tests use it to shorten the runs). On
    MANIAC the temporal model (``temporal_recipe``, default
    :data:`~training.train_temporal.TEMPORAL_DEFAULT`) is trained on the same
    split and seeds, its row under ``temporal`` (``balanced`` = per-step
    class-balanced, ``demo`` = the answer after the last keyframe). ``source`` is a folder
    dataset to reproduce on instead (named ``dataset``), as MANIAC is: its split, every family.
    """
    if not seeds:
        raise ValueError("at least one seed is required")
    from training.paths import data_dir

    root = data_root or data_dir()
    recipe = recipe or recipe_for("msrc9" if dataset == "msrc9" else "maniac", preset)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    gnet_runs: list[dict[str, dict[str, dict[str, float]]]] = []
    wl_runs: list[dict[str, dict[str, dict[str, float]]]] = []
    seconds: list[float] = []
    to_best: list[float] = []
    early: list[dict[str, list[dict[str, float]]]] = []
    temporal_runs: list[dict[str, dict[str, dict[str, float]]]] = []
    chain_runs: list[dict[str, dict[str, dict[str, float]]]] = []
    graphs = load_msrc9(root) if dataset == "msrc9" else None
    sequences = source or (maniac_dataset(root) if dataset == "maniac" else None)
    maniac = prepare_dataset(sequences, recipe) if sequences is not None else None
    for seed in seeds:
        if graphs is not None:
            data = prepare_msrc9(root, recipe, seed, msrc9_split(graphs, seed))
        else:
            assert maniac is not None
            data = maniac
        result = run(data, recipe, seed, out=out / f"seed{seed}", progress=progress)
        gnet_runs.append(_gnet_figures(result.metrics))
        seconds.append(result.trained.seconds)
        to_best.append(result.trained.seconds_to_best)
        if result.metrics.get("early_prediction"):
            early.append(result.metrics["early_prediction"])
        # MANIAC's split is fixed and the baseline deterministic: one run is all runs.
        if graphs is not None or not wl_runs:
            wl_runs.append(_wl_figures(data, seed))
        if sequences is not None:
            temporal = run_temporal_training(
                root,
                temporal_recipe or TEMPORAL_DEFAULT,
                seed,
                out / f"temporal-seed{seed}",
                progress=progress,
                dataset=sequences,
            )
            temporal_runs.append(_gnet_figures(temporal.metrics))
            _, _, chain_metrics = train_chain(
                root, chain_recipe or CHAIN_DEFAULT, seed, out / f"chain-seed{seed}", sequences
            )
            chain_runs.append(_gnet_figures(chain_metrics))

    results: dict[str, Any] = {
        "dataset": dataset,
        "preset": preset,
        "recipe": recipe.to_dict(),
        "seeds": seeds,
        **_tabulate(gnet_runs),
        "baseline_wl": _tabulate(wl_runs),
        **({"temporal": _tabulate(temporal_runs)} if temporal_runs else {}),
        **({"chain": _tabulate(chain_runs)} if chain_runs else {}),
        "train_seconds": {
            "mean": float(np.mean(seconds)),
            "std": float(np.std(seconds)),
            "runs": seconds,
        },
        "seconds_to_best": {"mean": float(np.mean(to_best)), "runs": to_best},
        "paper": PAPER.get(dataset, {}),
    }
    if early:
        results["early_prediction"] = {
            head: [
                {"fraction": point["fraction"], **summary([e[head][i]["accuracy"] for e in early])}
                for i, point in enumerate(early[0][head])
            ]
            for head in early[0]
        }
    if graphs is not None and folds:
        results["cross_validation"] = _cross_validate(graphs, recipe, seeds, folds, root, progress)
    results["wall_seconds"] = time.perf_counter() - started
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "results.md").write_text(results_markdown(results))
    return results


def _cross_validate(
    graphs: list[Any], recipe: Recipe, seeds: list[int], folds: int, root: Path, progress: bool
) -> dict[str, Any]:
    """Stratified k-fold CV repeated once per seed: GNet and WL on the same folds."""
    gnet, wl, per_seed_gnet, per_seed_wl = [], [], [], []
    for seed in seeds:
        seed_gnet, seed_wl = [], []
        for fold, split in enumerate(msrc9_folds(graphs, folds, seed)):
            data = prepare_msrc9(root, recipe, seed, split)
            result = run(data, recipe, seed * 1000 + fold, out=None, progress=progress)
            seed_gnet.append(result.metrics["splits"]["test"]["recognition"]["window"])
            seed_wl.append(_wl_figures(data, seed)["test"]["recognition"]["window"])
        gnet += seed_gnet
        wl += seed_wl
        per_seed_gnet.append(float(np.mean(seed_gnet)))
        per_seed_wl.append(float(np.mean(seed_wl)))
    return {
        "folds": folds,
        "repeats": len(seeds),
        "gnet": {**summary(gnet), "per_seed": summary(per_seed_gnet)},
        "baseline_wl": {**summary(wl), "per_seed": summary(per_seed_wl)},
    }
