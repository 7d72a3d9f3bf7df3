"""``gnet cv``: leave-demos-out cross-validation of several models on all MANIAC demos.

Every (model, fold, seed) unit is trained on the fold's training demos, chosen
on its validation demos and answered on its test demos; its answers are written
at once to ``DIR/units/<model>/fold<k>-seed<s>.json`` (through a temporary file
and a rename, so a unit is on disk whole or not at all). A unit whose file
exists is not trained again, so an interrupted run resumes where it stopped.
The figures of each unit are then summarised as mean and sample standard
deviation over folds × seeds, in percent (``DIR/results.json``), with a table
(``results.md``) and plots (:mod:`training.cv_report`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from training.cv_report import write_cv_report
from training.cv_units import Context, Record, Unit, run_units
from training.data.dataset import Dataset, maniac_dataset
from training.demo_answers import (
    FRACTIONS,
    HEADS,
    PERTURBATIONS,
    DemoAnswers,
    demo_confusion,
    head_figures,
)
from training.families import FAMILIES, MODELS
from training.families.serving_cost import summary
from training.folds import dataset_folds
from training.streams.scoring import summarise_streams


def _stat(values: Sequence[float]) -> dict[str, float]:
    runs = [100 * float(v) for v in values]
    return {
        "mean": float(np.mean(runs)),
        "std": float(np.std(runs, ddof=1)) if len(runs) > 1 else 0.0,
    }


def _write_atomically(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_suffix(path.suffix + ".tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


def unit_path(out: Path, model: str, fold: int, seed: int) -> Path:
    return out / "units" / model / f"fold{fold}-seed{seed}.json"


def summarise(units: Sequence[list[DemoAnswers]], classes: int = 8) -> dict[str, Any]:
    """``{head: {window, window_balanced, demo, demo_balanced: {mean, std}, early: {f: …}}}``
    over ``classes`` actions (MANIAC's 8 by default)."""
    out: dict[str, Any] = {}
    for head in HEADS:
        per_unit = [head_figures(u, head, classes) for u in units]
        figures: dict[str, Any] = {
            k: _stat([f[k] for f in per_unit])
            for k in ("window", "window_balanced", "demo", "demo_balanced")
        }
        figures["early"] = {f: _stat([u["early"][f] for u in per_unit]) for f in FRACTIONS}
        out[head] = figures
    return out


def cross_validate(
    models: Sequence[str],
    folds: int,
    seeds: int,
    out: Path,
    data_root: Path,
    options: dict[str, dict[str, Any]] | None = None,
    progress: bool = True,
    model_seeds: dict[str, int] | None = None,
    dataset: Dataset | None = None,
    jobs: int = 1,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) every unit, then write ``results.json``, ``results.md`` and plots.

    ``model_seeds`` runs a model on fewer seeds than ``seeds`` (a slow baseline on a
    busy machine); ``results.json`` then says how many units each model's figures hold.
    ``dataset`` is what is folded (default MANIAC under ``data_root``); a folder dataset's
    units are trained in its own vocabulary; its declared test folds (``test_folds``) replace
    the ``folds`` drawn. ``jobs`` local processes or a Dask ``scheduler`` address run the
    units (:mod:`training.cv_units`); the results are the same wherever they ran.
    """
    unknown = [m for m in models if m not in FAMILIES]
    if unknown:
        raise ValueError(f"unknown model(s) {unknown}; choose from {list(MODELS)}")
    if seeds < 1:
        raise ValueError(f"need at least one seed, got {seeds}")
    options = options or {}
    source = dataset or maniac_dataset(data_root)
    # MANIAC's units run as they always have (no vocabulary passed: the running figures hold).
    vocabulary = None if dataset is None else dataset.vocabulary
    classes = source.classes
    splits = dataset_folds(source, folds)
    folds = len(splits)
    seeds_of = {m: (model_seeds or {}).get(m, seeds) for m in models}
    # Seed-major: an interrupted run has whole seeds (every fold) done first.
    todo = [
        Unit(m, f.index, s, options.get(m, {}))
        for m in models
        for s in range(seeds_of[m])
        for f in splits
        if not unit_path(out, m, f.index, s).is_file()
    ]
    bar = tqdm(total=len(todo), desc="cv", unit="unit", disable=not progress)

    def done(unit: Unit, record: Record) -> None:
        _write_atomically(
            unit_path(out, unit.model, unit.fold, unit.seed), json.dumps(record) + "\n"
        )

    def tick(unit: Unit) -> None:
        bar.set_postfix(model=unit.model, fold=unit.fold, seed=unit.seed)
        bar.update()

    try:
        run_units(Context(splits, vocabulary), todo, done, jobs, scheduler, tick)
    finally:
        bar.close()

    results: dict[str, Any] = {
        "dataset": source.name,
        "demos": len(source.demos()),
        "folds": folds,
        "seeds": seeds,
        "models": {},
    }
    seconds: dict[str, float] = {}
    serving: dict[str, list[dict[str, float]]] = {}
    confusion: dict[str, dict[str, list[list[int]]]] = {}
    robust: dict[str, dict[str, Any]] = {}
    for model in models:
        records = [
            json.loads(unit_path(out, model, f, s).read_text())
            for f in range(folds)
            for s in range(seeds_of[model])
        ]
        units = [[DemoAnswers.from_dict(d) for d in r["demos"]] for r in records]
        results["models"][model] = summarise(units, len(classes))
        seconds[model] = float(sum(r["seconds"] for r in records))
        serving[model] = [r["serving"] for r in records if r.get("serving")]
        pooled = [a for u in units for a in u]
        confusion[model] = {h: demo_confusion(pooled, h, len(classes)).tolist() for h in HEADS}
        robust[model] = {
            condition: summarise(
                [[DemoAnswers.from_dict(d) for d in r["robustness"][condition]] for r in records],
                len(classes),
            )
            for condition in PERTURBATIONS
            if all(condition in r.get("robustness", {}) for r in records)
        }
    results["streams"] = summarise_streams(
        {
            m: [unit_path(out, m, f, s) for f in range(folds) for s in range(seeds_of[m])]
            for m in models
        },
        len(classes),
    )
    results["seconds"] = seconds
    results["serving"] = {
        m: summary(costs)
        for m, costs in serving.items()
        if costs and len(costs) == folds * seeds_of[m]
    }
    results["units"] = {m: folds * seeds_of[m] for m in models}
    _write_atomically(out / "results.json", json.dumps(results, indent=2) + "\n")
    # Demo-level confusion, summed over folds × seeds, beside (not in) results.json.
    matrices = {"classes": classes, "models": confusion}
    _write_atomically(out / "confusion.json", json.dumps(matrices, indent=2) + "\n")
    # Section 3 of issue 10 (reported, not asserted): the same figures on perturbed demos.
    _write_atomically(out / "robustness.json", json.dumps(robust, indent=2) + "\n")
    write_cv_report(out, results, matrices, robust)
    return results
