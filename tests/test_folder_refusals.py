"""Each refusal of a folder dataset, and each numeric flag, is one line and exit 2 before any
training: the line names the file and the field (issue 20)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from gnet_cli import main

KITCHEN = Path(__file__).resolve().parents[1] / "examples" / "kitchen"
PICK = Path("pick") / "pick_01.json"


def _edit(folder: Path, relative: Path, change: Callable[[dict], object]) -> Path:
    path = folder / relative
    body = json.loads(path.read_text())
    path.write_text(json.dumps(change(body)))
    return path


def _not_a_sequence(folder: Path) -> tuple[Path, str]:
    return _edit(folder, PICK, lambda body: {"frames": body["keyframes"]}), "keyframes"


def _no_action(folder: Path) -> tuple[Path, str]:
    def drop(body: dict) -> dict:
        del body["source"]["action"]
        return body

    return _edit(folder, PICK, drop), "source.action"


def _label_outside(folder: Path) -> tuple[Path, str]:
    def spoon(body: dict) -> dict:
        body["keyframes"][1]["nodes"][2]["label"] = "Spoon"
        return body

    return _edit(folder, PICK, spoon), "keyframes[1].nodes[2].label"


def _relation_outside(folder: Path) -> tuple[Path, str]:
    def above(body: dict) -> dict:
        body["keyframes"][0]["edges"][0]["relation"] = "above"
        return body

    return _edit(folder, PICK, above), "keyframes[0].edges[0].relation"


def _action_outside(folder: Path) -> tuple[Path, str]:
    def pour(body: dict) -> dict:
        body["source"]["action"] = "pour"
        return body

    return _edit(folder, PICK, pour), "source.action"


def _too_few_for_folds(folder: Path) -> tuple[Path, str]:
    path = folder / "dataset.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "folds": 6}))
    return path, "fewer than 6 folds"


def _single_action(folder: Path) -> tuple[Path, str]:
    (folder / "dataset.json").unlink()
    shutil.rmtree(folder / "place")
    shutil.rmtree(folder / "push")
    return folder, "single action"


def _empty(folder: Path) -> tuple[Path, str]:
    shutil.rmtree(folder)
    folder.mkdir()
    return folder, "no sequences"


def _duplicate(folder: Path) -> tuple[Path, str]:
    def rename(body: dict) -> dict:
        body["source"]["demo"] = "pick_01"
        return body

    return _edit(folder, Path("pick") / "pick_02.json", rename), "source.demo"


def _unknown_declared_field(folder: Path) -> tuple[Path, str]:
    path = folder / "dataset.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "colour": "red"}))
    return path, "colour"


def _segments(change: Callable[[int], list[dict]]) -> Callable[[Path], tuple[Path, str]]:
    """A pick demo given as two segments (pick, then place) spoilt by ``change``."""

    def case(folder: Path) -> tuple[Path, str]:
        def segmented(body: dict) -> dict:
            body["source"].pop("action", None)
            body["source"]["segments"] = change(len(body["keyframes"]))
            return body

        return _edit(folder, PICK, segmented), "source.segments"

    return case


CASES = {
    "segments with a gap": _segments(
        lambda n: [
            {"action": "pick", "start": 0, "end": 2},
            {"action": "place", "start": 3, "end": n},
        ]
    ),
    "overlapping segments": _segments(
        lambda n: [
            {"action": "pick", "start": 0, "end": 3},
            {"action": "place", "start": 2, "end": n},
        ]
    ),
    "segments past the last keyframe": _segments(
        lambda n: [
            {"action": "pick", "start": 0, "end": 2},
            {"action": "place", "start": 2, "end": n + 1},
        ]
    ),
    "segments that stop short": _segments(lambda n: [{"action": "pick", "start": 0, "end": n - 1}]),
    "an empty segment": _segments(
        lambda n: [
            {"action": "pick", "start": 0, "end": 0},
            {"action": "place", "start": 0, "end": n},
        ]
    ),
    "a segment's undeclared action": _segments(
        lambda n: [
            {"action": "pick", "start": 0, "end": 2},
            {"action": "pour", "start": 2, "end": n},
        ]
    ),
    "not a sequence": _not_a_sequence,
    "no source.action": _no_action,
    "label outside the declared vocabulary": _label_outside,
    "relation outside the declared vocabulary": _relation_outside,
    "action outside the declared vocabulary": _action_outside,
    "an action with fewer demos than folds": _too_few_for_folds,
    "a single action": _single_action,
    "an empty folder": _empty,
    "duplicate sequence names": _duplicate,
    "an unknown field of dataset.json": _unknown_declared_field,
}


@pytest.mark.parametrize("family", ["chain", "gnet"])
@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_folder_is_refused_before_training(
    case: str, family: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "data"
    shutil.copytree(KITCHEN, folder)
    at_fault, field = CASES[case](folder)
    out = tmp_path / "run"
    argv = ["train", "--dataset", str(folder), "--model", family, "--out", str(out)]
    assert main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("gnet train: error: ") and "Traceback" not in lines[0]
    assert str(at_fault) in lines[0] and field in lines[0], lines[0]
    assert not out.exists()  # nothing trained, nothing written


def test_cv_refuses_more_folds_than_an_action_has_demos(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["cv", "--dataset", str(KITCHEN), "--models", "chain", "--folds", "6"]
    assert main([*argv, "--out", str(tmp_path / "cv")]) == 2
    line = capsys.readouterr().err.strip()
    assert "'pick' has 5 sequence(s), fewer than 6 folds" in line and str(KITCHEN) in line
    assert not (tmp_path / "cv").exists()


FLAGS = [
    ["train", "--epochs", "-3"],
    ["train", "--epochs", "0"],
    ["train", "--batch-size", "0"],
    ["train", "--lr", "-0.1"],
    ["train", "--lr", "nan"],
    ["train", "--kl-weight", "-1"],
    ["train", "--trees", "0"],
    ["train", "--seed", "-1"],
    ["cv", "--out", "x", "--folds", "1"],
    ["cv", "--out", "x", "--seeds", "0"],
    ["cv", "--out", "x", "--epochs", "-1"],
    ["cv", "--out", "x", "--trees", "-5"],
    ["reproduce", "--out", "x", "--seeds", "0"],
    ["reproduce", "--out", "x", "--folds", "1"],
    ["train", "--dataset", "no/such/folder"],
    ["cv", "--out", "x", "--dataset", "no/such/folder"],
]


@pytest.mark.parametrize("argv", FLAGS, ids=[" ".join(a) for a in FLAGS])
def test_a_bad_number_is_a_usage_error_at_parse_time(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gnet {argv[0]}: error: argument")
    assert argv[-2] in lines[0]


def test_epochs_minus_three_is_refused_before_maniac_is_loaded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The case of the issue: it used to load MANIAC, train nothing and end in an IndexError.
    missing = tmp_path / "no-data"
    with pytest.raises(SystemExit) as stopped:
        main(["train", "--dataset", "maniac", "--epochs", "-3", "--data-dir", str(missing)])
    assert stopped.value.code == 2
    assert "--epochs: must be at least 1, got -3" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["cv", "reproduce"])
def test_cv_and_reproduce_refuse_a_bad_folder_alike(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "data"
    shutil.copytree(KITCHEN, folder)
    at_fault, field = _no_action(folder)
    out = tmp_path / "out"
    assert main([command, "--dataset", str(folder), "--out", str(out), "--seeds", "1"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"gnet {command}: error: ")
    assert str(at_fault) in lines[0] and field in lines[0]
    assert not out.exists()
