"""Data through one path (issue 26): declared test folds, ``source.group``, a ``source`` of
``action`` only, and MSRC-9 as a converter into the common :class:`Dataset`."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest

from gnet_cli import main
from training.cv import unit_path
from training.data.folder import load_folder
from training.data.msrc9 import CLASSES, msrc9_dataset
from training.data.sources import open_dataset

REPO = Path(__file__).resolve().parents[1]
KITCHEN = REPO / "examples" / "kitchen"
# Three "subjects": demos 01-02, 03-04 and 05 of every action.
SUBJECT = {"01": "anna", "02": "anna", "03": "ben", "04": "ben", "05": "cleo"}


def _kitchen(tmp_path: Path, folds: Any = None, group: bool = False) -> Path:
    """The kitchen example copied, with ``dataset.json``'s folds replaced (or dropped)."""
    folder = tmp_path / "kitchen"
    shutil.copytree(KITCHEN, folder)
    declaration = json.loads((folder / "dataset.json").read_text())
    declaration.pop("folds")
    if folds is not None:
        declaration["folds"] = folds
    (folder / "dataset.json").write_text(json.dumps(declaration))
    if group:
        for file in folder.glob("*/*.json"):
            body = json.loads(file.read_text())
            body["source"]["group"] = SUBJECT[file.stem[-2:]]
            file.write_text(json.dumps(body))
    return folder


def _tested(out: Path, folds: int) -> list[set[str]]:
    """The demos each fold's unit was tested on, as its record holds them."""
    return [
        {d["name"] for d in json.loads(unit_path(out, "sec", k, 0).read_text())["demos"]}
        for k in range(folds)
    ]


def _cv(folder: Path, out: Path, *extra: str) -> int:
    argv = ["cv", "--dataset", str(folder), "--models", "sec", "--seeds", "1"]
    return main([*argv, "--out", str(out), "--no-progress", *extra])


def test_declared_test_folds_are_exactly_the_folds_cv_tests(tmp_path: Path) -> None:
    declared = [
        [f"{a}_{n}" for a in ("pick", "place", "push") for n in ("01", "02")],
        [f"{a}_{n}" for a in ("pick", "place", "push") for n in ("03", "04")],
        [f"{a}_05" for a in ("pick", "place", "push")],
    ]
    folder = _kitchen(tmp_path, folds=declared)
    assert load_folder(folder, announce=None).test_folds == tuple(map(tuple, declared))
    assert _cv(folder, tmp_path / "cv") == 0
    assert _tested(tmp_path / "cv", 3) == [set(f) for f in declared]
    assert json.loads((tmp_path / "cv" / "results.json").read_text())["folds"] == 3


def test_a_group_per_sequence_folds_leave_one_group_out(tmp_path: Path) -> None:
    folder = _kitchen(tmp_path, group=True)
    assert _cv(folder, tmp_path / "cv") == 0
    by_group = [{n for n, g in SUBJECT.items() if g == s} for s in ("anna", "ben", "cleo")]
    expected = [{f"{a}_{n}" for a in ("pick", "place", "push") for n in ns} for ns in by_group]
    assert _tested(tmp_path / "cv", 3) == expected


def test_a_declared_fold_count_conflicting_with_declared_folds_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _kitchen(tmp_path, group=True)
    assert _cv(folder, tmp_path / "cv", "--folds", "5") == 2
    err = capsys.readouterr().err
    assert "--folds" in err and "3 test folds" in err and err.count("\n") == 1


@pytest.mark.parametrize(
    ("folds", "message"),
    [
        ([["pick_01"], ["nobody"]], "folds[1]: no sequence named 'nobody'"),
        ([["pick_01"], ["pick_01"]], "folds[1]: 'pick_01' is in test fold 0 too"),
        ([["pick_01"], ["pick_02"]], "folds: sequences ["),
        ([["pick_01"]], "folds: expected at least 2 test folds"),
        (
            [[f"pick_0{n}" for n in range(1, 6)], ["place_01"]],
            "folds[0]: holding it out leaves no training sequence of ['pick']",
        ),
    ],
)
def test_bad_declared_folds_are_refused_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], folds: Any, message: str
) -> None:
    folder = _kitchen(tmp_path, folds=folds)
    assert _cv(folder, tmp_path / "cv") == 2
    err = capsys.readouterr().err
    assert "dataset.json" in err and message in err and err.count("\n") == 1


def test_a_group_missing_from_one_sequence_is_refused_naming_the_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = _kitchen(tmp_path, group=True)
    file = folder / "push" / "push_03.json"
    body = json.loads(file.read_text())
    del body["source"]["group"]
    file.write_text(json.dumps(body))
    assert _cv(folder, tmp_path / "cv") == 2
    err = capsys.readouterr().err
    assert "push_03.json" in err and "source.group: missing" in err and err.count("\n") == 1


def test_a_source_of_action_only_trains(tmp_path: Path) -> None:
    folder = _kitchen(tmp_path)
    for file in folder.glob("*/*.json"):
        body = json.loads(file.read_text())
        body["source"] = {"action": body["source"]["action"]}
        file.write_text(json.dumps(body))
    dataset = load_folder(folder, announce=None)
    demo = dataset.splits["test"][0]
    assert demo.sequence.source is not None
    # The defaults: the dataset's name and the file's stem.
    assert (demo.sequence.source.dataset, demo.sequence.source.demo) == ("kitchen", demo.name)
    out = tmp_path / "run"
    argv = ["train", "--dataset", str(folder), "--model", "chain", "--trees", "10"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["dataset"] == "kitchen" and metrics["classes"] == ["pick", "place", "push"]


def test_a_json_lines_sequence_still_needs_its_demo_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = []
    for file in sorted(KITCHEN.glob("*/*.json")):
        body = json.loads(file.read_text())
        body["source"] = {"action": body["source"]["action"]}
        lines.append(json.dumps(body))
    path = tmp_path / "kitchen.jsonl"
    path.write_text("\n".join(lines) + "\n")
    assert _cv(path, tmp_path / "cv") == 2
    err = capsys.readouterr().err
    assert "kitchen.jsonl" in err and "line 1: source.demo" in err


def test_msrc9_is_a_dataset_of_one_keyframe_sequences(data_root: Path) -> None:
    dataset = msrc9_dataset(data_root)
    assert open_dataset("msrc9", data_root).demos() == dataset.demos()
    demos = dataset.demos()
    assert len(demos) == 221 and {len(d.sequence.keyframes) for d in demos} == {1}
    assert dataset.classes == list(CLASSES) and dataset.vocabulary.relations == ("adjacent",)
    assert sum(dataset.counts().values()) == 221
    assert dataset.fingerprint().startswith("sha256:") and len(dataset.files) == 4


@pytest.mark.slow
def test_cv_runs_msrc9_through_the_common_path(data_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "cv"
    argv = ["cv", "--dataset", "msrc9", "--models", "wl,gnet", "--folds", "3", "--seeds", "1"]
    argv += ["--epochs", "2", "--out", str(out), "--no-progress", "--data-dir", str(data_root)]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert (results["dataset"], results["demos"], results["folds"]) == ("msrc9", 221, 3)
    tested = [
        d["name"]
        for k in range(3)
        for d in json.loads(unit_path(out, "wl", k, 0).read_text())["demos"]
    ]
    assert sorted(tested) == sorted(d.name for d in msrc9_dataset(data_root).demos())
    # One graph, one step: its only answer is the demo's, and a one-head GNet reports
    # its recognition for the prediction head.
    wl = results["models"]["wl"]["recognition"]
    assert wl["window"] == wl["demo"] and wl["demo"]["mean"] > 70
    assert results["models"]["gnet"]["prediction"] == results["models"]["gnet"]["recognition"]
