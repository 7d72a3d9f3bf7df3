"""``gnet reproduce`` on shortened recipes: the files, their schema, and sane baselines."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np
import pytest

from training.families.chain import CHAIN_DEFAULT
from training.recipe import recipe_for
from training.reproduce import reproduce, summary
from training.train_temporal import TEMPORAL_DEFAULT

pytestmark = pytest.mark.slow


def test_summary_is_percent_mean_and_sample_std() -> None:
    s = summary([0.5, 0.7])
    assert s["runs"] == pytest.approx([50.0, 70.0])
    assert s["mean"] == pytest.approx(60.0)
    assert s["std"] == pytest.approx(14.1421356)
    assert summary([0.9])["std"] == 0.0


def _check_head(entry: dict, per_seed: list[dict] | None = None) -> None:
    """The summary is the mean and sample std of its runs; with ``per_seed`` (each run's
    ``metrics.json`` entry for this split and head) the runs are recomputed from each
    run's confusion matrix (window accuracy, class-balanced) and its demo figure."""
    assert {"mean", "std", "runs", "balanced", "demo"} <= set(entry)
    for figure in (entry, entry["balanced"], entry["demo"]):
        runs = figure["runs"]
        assert figure["mean"] == pytest.approx(sum(runs) / len(runs))
        if len(runs) > 1:
            assert figure["std"] == pytest.approx(statistics.stdev(runs))
        assert all(0.0 <= r <= 100.0 for r in runs)
    if per_seed is None:
        return
    assert len(entry["runs"]) == len(per_seed)
    for i, metrics in enumerate(per_seed):
        confusion = np.array(metrics["confusion"])
        window = 100 * np.trace(confusion) / confusion.sum()
        recall = np.diag(confusion)[confusion.sum(1) > 0] / confusion.sum(1)[confusion.sum(1) > 0]
        assert entry["runs"][i] == pytest.approx(window)
        assert entry["balanced"]["runs"][i] == pytest.approx(100 * recall.mean())
        assert entry["demo"]["runs"][i] == pytest.approx(100 * metrics["demo"])


def test_maniac_results_files(tmp_path: Path, data_root: Path) -> None:
    recipe = recipe_for("maniac").with_overrides(epochs=1)
    results = reproduce(
        "maniac",
        [0, 1],
        tmp_path,
        data_root=data_root,
        recipe=recipe,
        progress=False,
        temporal_recipe=TEMPORAL_DEFAULT.with_overrides(epochs=1),
        chain_recipe=CHAIN_DEFAULT.with_overrides(trees=10),
    )
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["dataset"] == "maniac" and on_disk["seeds"] == [0, 1]
    for split, folder in (("val", "validation"), ("test", "test")):
        for head in ("recognition", "prediction"):
            for key, prefix in (
                ("gnet", "seed"),
                ("temporal", "temporal-seed"),
                ("chain", "chain-seed"),
            ):
                per_seed = [
                    json.loads((tmp_path / f"{prefix}{s}" / "metrics.json").read_text())
                    for s in (0, 1)
                ]
                entry = on_disk[split][head] if key == "gnet" else on_disk[key][split][head]
                _check_head(entry, [m["splits"][folder][head] for m in per_seed])
    wl = on_disk["baseline_wl"]["test"]["recognition"]
    _check_head(wl)
    assert wl["mean"] > 50.0  # far above the 12.5 % of chance: the baseline really ran
    assert len(on_disk["early_prediction"]["recognition"]) == 10
    assert results["paper"]["recognition"]["test"] == 77.56
    table = (tmp_path / "results.md").read_text()
    assert "WL subtree + SVM" in table and "77.56" in table and "Temporal GNet" in table
    assert "Event-chain model" in table
    assert (tmp_path / "seed1" / "metrics.json").is_file()


def test_msrc9_results_with_cross_validation(tmp_path: Path, data_root: Path) -> None:
    recipe = recipe_for("msrc9").with_overrides(epochs=2)
    reproduce("msrc9", [0], tmp_path, data_root=data_root, folds=3, recipe=recipe, progress=False)
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["test"]) == {"recognition"}
    cv = results["cross_validation"]
    assert cv["folds"] == 3 and cv["repeats"] == 1
    assert len(cv["gnet"]["runs"]) == 3 and len(cv["baseline_wl"]["runs"]) == 3
    assert cv["baseline_wl"]["mean"] > 60.0
    assert "cross-validation" in (tmp_path / "results.md").read_text()
