"""``gnet cv`` end to end on tiny settings (2 folds, 1 seed, 1-2 epochs), on the real data."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest

from gnet_cli import main
from training.cv import unit_path
from training.data.maniac import load_maniac
from training.demo_answers import FRACTIONS
from training.folds import demo_folds

pytestmark = pytest.mark.slow
FIGURES = ("window", "window_balanced", "demo", "demo_balanced")


def test_folds_leave_every_demo_out_once_stratified(data_root: Path) -> None:
    demos = [d for split in load_maniac(data_root).values() for d in split]
    assert len(demos) == 120
    folds = demo_folds(demos, 5)
    tested = Counter(d.name for f in folds for d in f.test)
    assert set(tested) == {d.name for d in demos} and set(tested.values()) == {1}
    for fold in folds:
        assert set(Counter(d.label for d in fold.test).values()) == {3}
        assert set(Counter(d.label for d in fold.validation).values()) == {2}
        names = [{d.name for d in part} for part in (fold.training, fold.validation, fold.test)]
        assert not names[0] & names[1] and not names[0] & names[2] and not names[1] & names[2]
        assert sum(map(len, names)) == 120
    # The folds are part of the protocol: the same every time.
    assert [d.name for d in demo_folds(demos, 5)[3].test] == [d.name for d in folds[3].test]


def test_cv_end_to_end_and_resumes(
    tmp_path: Path, data_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cv"
    argv = ["cv", "--models", "chain,temporal,gnet,wl,sec", "--folds", "2", "--seeds", "1"]
    argv += ["--epochs", "1", "--trees", "10", "--out", str(out), "--no-progress"]
    argv += ["--data-dir", str(data_root)]
    assert main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert (results["dataset"], results["folds"], results["seeds"]) == ("maniac", 2, 1)
    assert set(results["models"]) == {"chain", "temporal", "gnet", "wl", "sec"}
    for model, heads in results["models"].items():
        assert results["seconds"][model] > 0
        units = [json.loads(unit_path(out, model, f, 0).read_text()) for f in (0, 1)]
        assert sum(len(u["demos"]) for u in units) == 120  # every demo tested once
        for head in ("recognition", "prediction"):
            for figure in FIGURES:
                assert {"mean", "std"} == set(heads[head][figure])
            assert list(heads[head]["early"]) == list(FRACTIONS)
            # demo accuracy is the early curve's last point, by definition
            assert heads[head]["demo"]["mean"] == pytest.approx(heads[head]["early"]["1.0"]["mean"])
            # recomputed from the stored answers: the mean over the two folds
            right = [
                sum(d["answers"]["1.0"][head] == d["label"] for d in u["demos"]) / len(u["demos"])
                for u in units
            ]
            assert heads[head]["demo"]["mean"] == pytest.approx(50 * sum(right))
    # The baselines without a prediction head report their recognition answer there too.
    for model in ("wl", "sec"):
        assert results["models"][model]["prediction"] == results["models"][model]["recognition"]
    # A learned model is far above the 12.5 % of chance even this short; WL and SEC fit fully.
    assert results["models"]["wl"]["recognition"]["demo"]["mean"] > 40
    assert results["models"]["sec"]["recognition"]["demo"]["mean"] > 25
    # Ten trees already beat every one-epoch network; its perturbed answers are reported.
    chain = results["models"]["chain"]["recognition"]["demo"]["mean"]
    assert chain > 60
    robustness = json.loads((out / "robustness.json").read_text())
    assert set(robustness["chain"]) == {
        "repeated",
        "spurious",
        "no_positions",
        "rescaled",
        "flicker",
        "missed",
    }
    # Every family that answers after each keyframe is scored on the folds' streams too
    # (wl steps by window and has no answer per keyframe); a timeline picture each.
    for boundary in ("cut", "carried"):
        scored = results["streams"][boundary]
        assert set(scored) == {"chain", "temporal", "gnet", "sec"}
        for figures in scored.values():
            assert 0 <= figures["recognition"]["keyframe"]["mean"] <= 100
            assert figures["recognition"]["delay"]["mean"] >= 0
            assert "next_action" in figures["prediction"]
        assert (out / f"timeline-{boundary}-gnet.png").stat().st_size > 0
    assert "## Streams" in (out / "results.md").read_text()
    record = json.loads(unit_path(out, "chain", 0, 0).read_text())
    for stream in record["streams"]["carried"]:
        assert len(stream["truth"]) == len(stream["steps"]["recognition"])
    # A keyframe sent twice is no event, and no unit or origin changes the chain's answer.
    assert robustness["chain"]["repeated"]["recognition"]["demo"]["mean"] == chain
    rescaled = robustness["chain"]["rescaled"]["recognition"]["demo"]["mean"]
    assert abs(rescaled - chain) <= 100 / 60  # float32 digits may move one split of one tree
    table = (out / "results.md").read_text()
    assert "| temporal | recognition |" in table and "majority vote" in table
    # What serving costs, beside the accuracy, for the family that says (the chain's forests).
    assert set(results["serving"]) == {"chain"}
    costs = [json.loads(unit_path(out, "chain", f, 0).read_text())["serving"] for f in (0, 1)]
    for cost in costs:
        assert 0 < cost["model_onnx_mb"] <= cost["loaded_mb"] and cost["step_ms"] > 0
    mean = results["serving"]["chain"]["model_onnx_mb"]["mean"]
    assert mean == pytest.approx(sum(c["model_onnx_mb"] for c in costs) / 2)
    assert "## Serving cost" in table and "| chain | " in table.split("## Serving cost")[1]
    assert (out / "early.png").stat().st_size > 0
    assert (out / "confusion-temporal-prediction.png").stat().st_size > 0
    capsys.readouterr()

    # Resumed: no unit is trained again (their files are left as they were).
    stamps = {p: p.stat().st_mtime_ns for p in (out / "units").rglob("*.json")}
    assert len(stamps) == 10
    assert main(argv) == 0
    assert {p: p.stat().st_mtime_ns for p in (out / "units").rglob("*.json")} == stamps
    assert json.loads((out / "results.json").read_text())["models"] == results["models"]


def test_cv_refuses_unknown_models_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["cv", "--models", "temporal,nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "nope" in err and err.count("\n") == 1
