"""``gnet evaluate`` scores a published version as the service answers it: offline through
``service.runtime``, and over ``--url`` against a real ``gnet serve`` (issue 20)."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from gnet_cli import main
from tests.service_fixtures import Server

KITCHEN = Path(__file__).resolve().parents[1] / "examples" / "kitchen"
FAMILIES = {"chain": ["--trees", "10"], "gnet": ["--epochs", "1"]}


@pytest.fixture(scope="module")
def published(data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store with a MANIAC chain model and a GNet, trained with tiny settings."""
    root = tmp_path_factory.mktemp("evaluate")
    for family, tiny in FAMILIES.items():
        argv = ["train", "--dataset", "maniac", "--model", family, *tiny, "--no-progress"]
        argv += ["--data-dir", str(data_root), "--out", str(root / f"run-{family}")]
        assert main([*argv, "--publish", f"maniac-{family}", "--store", str(root / "store")]) == 0
    return root / "store"


@pytest.fixture(scope="module")
def test_demos(data_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """MANIAC's test demos as the API's JSON (the split the models did not train on)."""
    every = tmp_path_factory.mktemp("every")
    assert main(["export-demo", "--all", "--out", str(every), "--data-dir", str(data_root)]) == 0
    chosen = tmp_path_factory.mktemp("test-demos")
    for path in sorted(every.glob("*_*.json")):
        if json.loads(path.read_text())["source"]["split"] == "test":
            shutil.copy(path, chosen / path.name)
    return chosen


@pytest.fixture(scope="module")
def server(published: Path) -> Iterator[Server]:
    running = Server(published)
    yield running
    running.stop()


def _evaluate(*argv: str) -> tuple[int, dict[str, Any], dict[str, Any]]:
    out = Path(argv[argv.index("--out") + 1])
    code = main(["evaluate", *argv])
    if code != 0:
        return code, {}, {}
    return (
        code,
        json.loads((out / "metrics.json").read_text()),
        json.loads((out / "answers.json").read_text()),
    )


@pytest.mark.parametrize("family", list(FAMILIES))
def test_offline_and_url_scores_are_predicts_answers(
    family: str, published: Path, test_demos: Path, server: Server, tmp_path: Path
) -> None:
    name = f"maniac-{family}"
    code, offline, answers = _evaluate(
        "--model", f"{name}@1", "--data", str(test_demos), "--store", str(published),
        "--out", str(tmp_path / "offline"),
    )  # fmt: skip
    assert code == 0 and offline["mismatch"]["scored"] == 16 == len(answers)
    # Every demo's answer after every keyframe is what POST /predict says on that prefix.
    for path in sorted(test_demos.glob("*.json")):
        body = json.loads(path.read_text())
        listed = answers[body["source"]["demo"]]
        assert len(listed["recognition"]) == len(body["keyframes"])
        for t in range(1, len(body["keyframes"]) + 1):
            reply = httpx.post(
                f"{server.url}/v1/models/{name}/predict",
                json={"keyframes": body["keyframes"][:t]},
                timeout=30,
            ).json()
            assert reply["version"] == 1
            for head in ("recognition", "prediction"):
                assert listed[head][t - 1] == reply[head]["label"], (path.name, t, head)
    code, over_http, url_answers = _evaluate(
        "--model", name, "--data", str(test_demos), "--url", server.url,
        "--out", str(tmp_path / "url"),
    )  # fmt: skip
    assert code == 0 and url_answers == answers
    assert over_http["splits"] == offline["splits"] and over_http["model"] == f"{name}:1"
    figures = offline["splits"]["data"]["recognition"]
    assert len(figures["confusion"]) == 8 and sum(map(sum, figures["demo_confusion"])) == 16


def test_a_vocabulary_mismatch_is_counted_or_stops_the_run(
    published: Path, test_demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mixed = tmp_path / "mixed"
    shutil.copytree(test_demos, mixed)
    for path in sorted(KITCHEN.glob("pick/*.json"))[:2]:
        shutil.copy(path, mixed / path.name)
    argv = ["--model", "maniac-chain", "--data", str(mixed), "--store", str(published)]
    code, metrics, answers = _evaluate(*argv, "--out", str(tmp_path / "lenient"))
    assert code == 0 and len(answers) == 16
    assert metrics["mismatch"] == {
        "sequences": 18,
        "scored": 16,
        "unknown_object_classes": {"Gripper": 2, "Mug": 2, "Shelf": 2, "Table": 2},
        "unknown_relations": {"apart": 2},
        "unknown_actions": {"pick": 2},
    }
    assert "2 of 18 sequences outside maniac-chain:1's vocabulary" in capsys.readouterr().err
    code, _, _ = _evaluate(*argv, "--strict", "--out", str(tmp_path / "strict"))
    assert code == 2 and not (tmp_path / "strict").exists()
    line = capsys.readouterr().err.strip()
    assert line.startswith("gnet evaluate: error: ") and "'Gripper': 2" in line


@pytest.mark.parametrize("tag", ["nosuch", "maniac-chain@7", "maniac-chain:staging"])
def test_a_model_version_or_alias_not_there_exits_2(
    tag: str, published: Path, test_demos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--model", tag, "--data", str(test_demos), "--store", str(published)]
    code, _, _ = _evaluate(*argv, "--out", str(tmp_path / "out"))
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gnet evaluate: error: ")
    code = main(["store", "show", tag.replace("@", ":"), "--store", str(published)])
    assert code == 2


def test_a_server_not_there_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--model", "maniac", "--data", str(KITCHEN), "--url", "http://127.0.0.1:9"]
    code, _, _ = _evaluate(*argv, "--out", str(tmp_path / "out"))
    assert code == 2 and not (tmp_path / "out").exists()
    line = capsys.readouterr().err.strip()
    assert line.startswith("gnet evaluate: error: http://127.0.0.1:9: cannot reach the server")
