"""Folder datasets in the API's own JSON (issue 20): MANIAC's round trip, the kitchen example
trained and evaluated by every family, cv and reproduce on a folder, and the refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from gnet_cli import main
from training.data.dataset import maniac_dataset
from training.data.folder import load_folder
from training.data.maniac import ACTIONS, OBJECT_LABELS

REPO = Path(__file__).resolve().parents[1]
KITCHEN = REPO / "examples" / "kitchen"
TINY = {"gnet": ["--epochs", "1"], "temporal": ["--epochs", "1"], "chain": ["--trees", "10"]}


@pytest.fixture(scope="module")
def exported(data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Every MANIAC demo as the API's JSON, as ``gnet export-demo --all`` writes it."""
    out = tmp_path_factory.mktemp("maniac-json")
    assert main(["export-demo", "--all", "--out", str(out), "--data-dir", str(data_root)]) == 0
    return out


def _train(dataset: str, family: str, out: Path, *extra: str) -> dict[str, Any]:
    argv = ["train", "--dataset", dataset, "--model", family, "--out", str(out)]
    assert main([*argv, "--no-progress", *TINY[family], *extra]) == 0
    metrics: dict[str, Any] = json.loads((out / "metrics.json").read_text())
    return metrics


def test_an_exported_maniac_folder_loads_as_the_builtin_split(
    data_root: Path, exported: Path
) -> None:
    builtin, folder = maniac_dataset(data_root), load_folder(exported, announce=None)
    assert folder.vocabulary == builtin.vocabulary
    for split in ("training", "validation", "test"):
        a, b = builtin.splits[split], folder.splits[split]
        assert [d.name for d in a] == [d.name for d in b] and len(a) > 0
        assert all(x.sequence.keyframes == y.sequence.keyframes for x, y in zip(a, b, strict=True))
        assert {d.split for d in b} == {split}


@pytest.mark.parametrize("family", ["chain", "temporal", "gnet"])
def test_training_from_the_exported_folder_gives_the_builtin_metrics(
    family: str, data_root: Path, exported: Path, tmp_path: Path
) -> None:
    builtin = _train("maniac", family, tmp_path / "a", "--data-dir", str(data_root))
    folder = _train(str(exported), family, tmp_path / "b")
    assert folder["splits"] == builtin["splits"]
    assert folder["spec"] == builtin["spec"]


def test_the_kitchen_example_is_not_maniac() -> None:
    kitchen = load_folder(KITCHEN, announce=None)
    assert not set(kitchen.vocabulary.object_labels) & set(OBJECT_LABELS)
    assert not set(kitchen.classes) & set(ACTIONS)
    assert kitchen.counts() == {"pick": 5, "place": 5, "push": 5}
    assert [len(v) for v in kitchen.splits.values()] == [9, 3, 3]


@pytest.mark.parametrize("family", ["chain", "temporal", "gnet"])
def test_every_family_trains_publishes_and_evaluates_on_the_kitchen_example(
    family: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store = tmp_path / "store"
    publish = ["--publish", "k", "--store", str(store)]
    metrics = _train(str(KITCHEN), family, tmp_path / "run", *publish)
    assert metrics["dataset"] == "kitchen" and metrics["classes"] == ["pick", "place", "push"]
    assert set(metrics["splits"]) == {"training", "validation", "test"}
    assert list((tmp_path / "run").glob("confusion_test_*.png"))
    out = tmp_path / "evaluate"
    argv = ["evaluate", "--model", "k@1", "--data", str(KITCHEN), "--store", str(store)]
    assert main([*argv, "--out", str(out)]) == 0
    scored = json.loads((out / "metrics.json").read_text())
    assert scored["model"] == "k:1" and scored["family"] == family
    assert scored["mismatch"]["scored"] == 15
    head = scored["splits"]["data"]["recognition"]
    assert {"window", "window_balanced", "demo", "demo_balanced", "early"} <= set(head)
    assert sum(map(sum, head["demo_confusion"])) == 15
    assert (out / "confusion_data_recognition.png").stat().st_size > 0
    capsys.readouterr()
    assert main(["store", "show", "k", "--store", str(store)]) == 0
    shown = capsys.readouterr().out
    assert "trained on kitchen (sha256:" in shown and "(pick 5, place 5, push 5)" in shown


def test_cv_and_reproduce_run_on_a_folder(tmp_path: Path) -> None:
    from training.families import MODELS
    from training.families.chain_model import ChainRecipe
    from training.recipe import recipe_for
    from training.reproduce import reproduce
    from training.train_temporal import TEMPORAL_DEFAULT

    # Every family gnet cv knows, in the kitchen's vocabulary.
    argv = ["cv", "--dataset", str(KITCHEN), "--models", ",".join(MODELS), "--seeds", "1"]
    argv += ["--trees", "10", "--epochs", "1", "--out", str(tmp_path / "cv"), "--no-progress"]
    assert main(argv) == 0
    results = json.loads((tmp_path / "cv" / "results.json").read_text())
    assert results["dataset"] == "kitchen" and results["folds"] == 3  # dataset.json's folds
    assert set(results["models"]) == set(MODELS)
    confusion = json.loads((tmp_path / "cv" / "confusion.json").read_text())
    assert confusion["classes"] == ["pick", "place", "push"]
    assert sum(map(sum, confusion["models"]["chain"]["recognition"])) == 15
    kitchen = load_folder(KITCHEN, announce=None)
    done = reproduce(
        "kitchen",
        [0],
        tmp_path / "reproduce",
        recipe=recipe_for("maniac").with_overrides(epochs=1),
        temporal_recipe=TEMPORAL_DEFAULT.with_overrides(epochs=1),
        chain_recipe=ChainRecipe(trees=10),
        source=kitchen,
    )
    assert {"test", "temporal", "chain"} <= set(done) and done["dataset"] == "kitchen"


def _kitchen_lines() -> list[str]:
    return [p.read_text().strip() for p in sorted(KITCHEN.glob("*/*.json"))]


def test_a_json_lines_file_without_a_declaration_is_inferred_and_announced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "kitchen.jsonl"
    data.write_text("\n".join(_kitchen_lines()) + "\n")
    out = tmp_path / "run"
    assert main(["train", "--dataset", str(data), "--model", "chain", "--trees", "10",
                 "--out", str(out)]) == 0  # fmt: skip
    said = capsys.readouterr().out
    assert (
        f"{data}: inferred (no dataset.json declares them): object_labels "
        "['Gripper', 'Mug', 'Shelf', 'Table']; relations ['apart', 'touching']; "
        "actions ['pick', 'place', 'push']"
    ) in said
    assert "15 sequences (pick 5, place 5, push 5); split training 9, validation 3, test 3" in said
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["dataset"] == "kitchen" and metrics["spec"]["null_relations"] == []


def test_a_declared_split_is_kept(tmp_path: Path) -> None:
    folder = tmp_path / "data"
    shutil.copytree(KITCHEN, folder)
    declaration = json.loads((folder / "dataset.json").read_text())
    test = ["pick_01", "place_01", "push_01"]
    validation = ["pick_02", "place_02", "push_02"]
    training = [f"{a}_0{n}" for a in ("pick", "place", "push") for n in (3, 4, 5)]
    declaration["split"] = {"training": training, "validation": validation, "test": test}
    (folder / "dataset.json").write_text(json.dumps(declaration))
    kitchen = load_folder(folder, announce=None)
    assert [d.name for d in kitchen.splits["test"]] == test
    assert sorted(d.name for d in kitchen.splits["training"]) == sorted(training)
    assert kitchen.vocabulary.null_relations == ("apart",)
    assert kitchen.vocabulary.hand_labels == ("Gripper",)


@pytest.mark.parametrize("flags", [{}, {"position_features": True, "relation_changes": True},
                                   {"temporal_edges": False, "node_positions": True}])  # fmt: skip
def test_maniacs_vocabulary_builds_maniacs_specs(flags: dict[str, bool]) -> None:
    # The units of a running MANIAC cross-validation keep their inputs: same specs either way.
    from training.data.dataset import maniac_vocabulary
    from training.data.maniac import maniac_spec
    from training.families.chain import CHAIN_DEFAULT, chain_spec, chain_spec_for
    from training.families.chain_model import ChainRecipe

    assert maniac_vocabulary().input_spec(**flags) == maniac_spec(**flags)
    for recipe in (CHAIN_DEFAULT, ChainRecipe(object_classes=False)):
        assert chain_spec_for(maniac_vocabulary(), recipe) == chain_spec(recipe)
