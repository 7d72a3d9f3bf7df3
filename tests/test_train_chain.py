"""``gnet train --model chain`` fits on every demo its choices do not need (issue 26)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from gnet_cli import main
from training.data.dataset import maniac_dataset
from training.families.chain import CHAIN_DEFAULT, answers, chain_spec_for, fit
from training.sequence_report import split_metrics

pytestmark = pytest.mark.slow


def test_gnet_train_chain_fits_on_training_and_validation(data_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["train", "--model", "chain", "--trees", "10", "--out", str(out), "--no-progress"]
    assert main([*argv, "--data-dir", str(data_root)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    dataset = maniac_dataset(data_root)
    fit_on = dataset.splits["training"] + dataset.splits["validation"]
    assert len(fit_on) == 104  # MANIAC's 120 demos less its 16 test demos
    assert metrics["fit_on"] == {
        "splits": ["training", "validation"],
        "demos": [d.name for d in fit_on],
    }
    report = (out / "report.md").read_text()
    assert "Fit on the training and validation demos (104: Chopping_01" in report
    # The forests are those of a fit on exactly these demos: the test figures agree.
    recipe = CHAIN_DEFAULT.with_overrides(trees=10)
    trained = fit(recipe, chain_spec_for(dataset.vocabulary, recipe), dataset.classes, fit_on, 0)
    test = split_metrics(answers(trained, dataset.splits["test"]), len(dataset.classes))
    assert json.loads(json.dumps(test)) == metrics["splits"]["test"]


@pytest.mark.parametrize("family", ["sec", "wl"])
def test_the_baselines_train_through_the_protocol_on_training_and_validation(
    family: str, tmp_path: Path
) -> None:
    kitchen = Path(__file__).resolve().parents[1] / "examples" / "kitchen"
    out = tmp_path / family
    argv = ["train", "--dataset", str(kitchen), "--model", family, "--out", str(out)]
    assert main([*argv, "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["family"] == family and metrics["fit_on"]["splits"] == ["training", "validation"]
    assert len(metrics["fit_on"]["demos"]) == 12  # the kitchen's 9 + 3
    assert set(metrics["splits"]) == {"training", "validation", "test"}
    assert metrics["model"]["family"] == family
    assert "Fit on the training and validation demos (12)" in (out / "report.md").read_text()


def test_a_baseline_cannot_be_published(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["train", "--model", "wl", "--publish", "x", "--store", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--model wl cannot be served" in err and err.count("\n") == 1


def test_spurious_streams_add_a_copy_of_each_training_stream_with_one_more_track(
    data_root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import training.families.chain as chain_family

    seen: list[list[Any]] = []  # the sequences each fit featurises
    real = chain_family.featurize_aged

    def recording(featurizer: Any, demos: Any) -> Any:
        seen.append(list(demos))
        return real(featurizer, demos)

    monkeypatch.setattr(chain_family, "featurize_aged", recording)
    dataset = maniac_dataset(data_root)
    by_action = {
        c: [d for d in dataset.splits["training"] if d.label == c] for c in dataset.classes
    }
    training = [d for demos in by_action.values() for d in demos[:2]]  # two of each action
    base = CHAIN_DEFAULT.with_overrides(trees=2, training_streams=2, augment=())
    for spurious in (False, True):
        recipe = base.with_overrides(spurious_streams=spurious)
        fit(recipe, chain_spec_for(dataset.vocabulary, recipe), dataset.classes, training, 0)
    plain, augmented = seen
    streams = plain[len(training) :]  # 2 streams of each boundary kind
    assert len(streams) == 4 and augmented[: len(plain)] == plain
    copies = augmented[len(plain) :]
    assert len(copies) == len(streams)
    for stream, copy in zip(streams, copies, strict=True):
        assert copy.labels == stream.labels
        ids = [{n.id for n in k.nodes} for k in stream.sequence.keyframes]
        for before, after in zip(ids, copy.sequence.keyframes, strict=True):
            assert len({n.id for n in after.nodes} - before) == 1  # one spurious track more
