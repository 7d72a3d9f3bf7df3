"""Training on real MANIAC data: the loss falls, runs repeat, reports and checkpoints are whole."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from gnet_cli import main
from scene_graph import Sequence, featurize_window
from training.checkpoint import load_checkpoint
from training.data.maniac import load_maniac
from training.evaluate import predict
from training.experiment import Prepared, prepare_maniac, run
from training.recipe import Recipe, recipe_for
from training.train import train

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def small_recipe() -> Recipe:
    return recipe_for("maniac").with_overrides(epochs=6)


@pytest.fixture(scope="module")
def maniac(data_root: Path, small_recipe: Recipe) -> Prepared:
    return prepare_maniac(data_root, small_recipe)


@pytest.fixture(scope="module")
def subset(maniac: Prepared) -> Prepared:
    """Two demos per action, their first windows only: seconds to train."""

    def first_demos(split: str, per_action: int) -> set[int]:
        chosen: dict[str, list[int]] = {}
        for i, demo in enumerate(maniac.sequences[split]):
            chosen.setdefault(demo.label, []).append(i)
        return {i for ids in chosen.values() for i in ids[:per_action]}

    keep = {s: first_demos(s, 2) for s in ("training", "validation", "test")}
    windows = {
        s: [w for w in ws if w.sequence_index in keep[s]][:200] for s, ws in maniac.windows.items()
    }
    return replace(maniac, windows=windows)


def test_loss_falls(subset: Prepared, small_recipe: Recipe) -> None:
    trained = train(
        small_recipe,
        subset.spec,
        subset.classes,
        subset.windows["training"],
        subset.windows["validation"],
        seed=0,
        progress=False,
    )
    losses = [h["train_loss"] for h in trained.history]
    assert losses[-1] < 0.8 * losses[0], losses
    assert 0 <= trained.best_epoch < small_recipe.epochs


def test_same_seed_same_run(subset: Prepared) -> None:
    recipe = recipe_for("maniac").with_overrides(epochs=2)
    runs = [
        train(
            recipe,
            subset.spec,
            subset.classes,
            subset.windows["training"],
            subset.windows["validation"],
            seed=7,
            progress=False,
        )
        for _ in range(2)
    ]
    strip = [[{k: v for k, v in h.items() if k != "seconds"} for h in r.history] for r in runs]
    assert strip[0] == strip[1]
    for name, tensor in runs[0].model.state_dict().items():
        assert torch.equal(tensor, runs[1].model.state_dict()[name]), name
    other = train(
        recipe,
        subset.spec,
        subset.classes,
        subset.windows["training"],
        subset.windows["validation"],
        seed=8,
        progress=False,
    )
    assert other.history[0]["train_loss"] != runs[0].history[0]["train_loss"]


def test_report_folder_and_checkpoint(tmp_path: Path, subset: Prepared) -> None:
    recipe = recipe_for("maniac").with_overrides(epochs=2)
    data = replace(subset, sequences={**subset.sequences, "test": subset.sequences["test"][:4]})
    result = run(data, recipe, seed=0, out=tmp_path, progress=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert set(metrics["splits"]) == {"training", "validation", "test"}
    for head in ("recognition", "prediction"):
        figures = metrics["splits"]["test"][head]
        assert {"window", "balanced", "demo", "confusion"} <= set(figures)
        assert len(figures["confusion"]) == 8
        curve = metrics["early_prediction"][head]
        assert [p["fraction"] for p in curve] == [round(0.1 * i, 1) for i in range(1, 11)]
    for png in (
        "learning_curves",
        "early_prediction",
        "confusion_test_recognition",
        "confusion_validation_prediction",
    ):
        assert (tmp_path / f"{png}.png").read_bytes()[:4] == b"\x89PNG"
    table = (tmp_path / "report.md").read_text()
    assert "77.56" in table and "65.34" in table  # the paper's test figures beside ours

    model, spec, classes = load_checkpoint(tmp_path / "checkpoint")
    assert spec == data.spec and classes == data.classes
    again = predict(model, data.windows["test"])
    torch.testing.assert_close(
        torch.from_numpy(again.probabilities["recognition"]),
        torch.from_numpy(result.predictions["test"].probabilities["recognition"]),
    )


def test_gnet_train_command(tmp_path: Path, data_root: Path) -> None:
    out = tmp_path / "run"
    code = main(
        [
            "train",
            "--epochs",
            "1",
            "--seed",
            "3",
            "--out",
            str(out),
            "--no-progress",
            "--data-dir",
            str(data_root),
        ]
    )
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["seed"] == 3 and metrics["recipe"]["epochs"] == 1
    assert (out / "checkpoint" / "model.safetensors").stat().st_size > 0


def test_export_demo_round_trips(tmp_path: Path, data_root: Path) -> None:
    target = tmp_path / "stirring.json"
    assert (
        main(["export-demo", "Stirring_14", "--out", str(target), "--data-dir", str(data_root)])
        == 0
    )
    sequence = Sequence.model_validate_json(target.read_text())
    demo = next(d for d in load_maniac(data_root)["test"] if d.name == "Stirring_14")
    assert sequence.keyframes == demo.sequence.keyframes
    assert sequence.source is not None
    assert (sequence.source.demo, sequence.source.split) == ("Stirring_14", "test")
    assert sequence.source.action == "stirring"
    assert sequence.source.keyframe_ids == list(demo.keyframe_ids)
    assert len(demo.keyframe_ids) == len(demo.sequence.keyframes)
    spec = prepare_maniac(data_root, recipe_for("maniac")).spec
    a = featurize_window(sequence.keyframes[:4], spec)
    b = featurize_window(demo.sequence.keyframes[:4], spec)
    assert (a.x == b.x).all() and (a.edge_index == b.edge_index).all()


def test_export_demo_unknown_name_fails(tmp_path: Path, data_root: Path, capsys) -> None:
    code = main(
        [
            "export-demo",
            "Stirring_99",
            "--out",
            str(tmp_path / "x.json"),
            "--data-dir",
            str(data_root),
        ]
    )
    assert code == 2
    assert "Stirring_99" in capsys.readouterr().err
