"""``gnet cv``'s table and plots: results.md, early.png, confusion-<model>-<head>.png."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # no display on servers and CI
import matplotlib.pyplot as plt
import numpy as np

from training.demo_answers import FRACTIONS, HEADS, PERTURBATIONS
from training.families import FAMILIES
from training.report import plot_confusion
from training.streams.report import plot_timelines, streams_markdown


def _of(model: str, what: str, default: object) -> object:
    """A family's class attribute, read from the table when the report is written."""
    entry = FAMILIES.get(model)
    return default if entry is None else getattr(entry, what)


def _cell(figure: dict[str, float]) -> str:
    return f"{figure['mean']:.1f} ± {figure['std']:.1f}"


def cv_markdown(results: dict[str, Any]) -> str:
    folds, seeds = results["folds"], results["seeds"]
    dataset = results.get("dataset", "maniac")
    name = "MANIAC" if dataset == "maniac" else dataset
    lines = [
        f"# Leave-demos-out cross-validation on {name} ({folds} folds × {seeds} seeds)",
        "",
        f"All {results.get('demos', 120)} demos, each in one test fold (stratified by action); "
        f"mean ± sample std over the {folds * seeds} fold × seed runs, in %. `window`: per step "
        "(a keyframe for a sequence model, a window for a windowed one); `demo`: the answer at "
        "the end of each demo, by the model's rule; `*_bal.`: mean per-class recall; `early f`: "
        "demos right after a fraction f of their keyframes.",
        "",
        "| model | head | step | window | window_bal. | demo | demo_bal. | early 0.1 | early 0.5 "
        "| demo rule | seconds |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for model, heads in results["models"].items():
        for head in HEADS:
            f = heads[head]
            name = head
            if head == "prediction" and not _of(model, "prediction_head", True):
                name = "prediction (= recognition; no prediction head)"
            lines.append(
                f"| {model} | {name} | {_of(model, 'step', '?')} | {_cell(f['window'])} "
                f"| {_cell(f['window_balanced'])} | {_cell(f['demo'])} "
                f"| {_cell(f['demo_balanced'])} | {_cell(f['early']['0.1'])} "
                f"| {_cell(f['early']['0.5'])} | {_of(model, 'demo_rule', '?')} "
                f"| {results['seconds'][model]:.0f} |"
            )
    lines += ["", "## Early curves (demo accuracy after a fraction of each demo, %)", ""]
    lines.append("| model | head | " + " | ".join(FRACTIONS) + " |")
    lines.append("|---|---|" + "---|" * len(FRACTIONS))
    for model, heads in results["models"].items():
        for head in HEADS:
            early = heads[head]["early"]
            row = " | ".join(f"{early[f]['mean']:.1f}" for f in FRACTIONS)
            lines.append(f"| {model} | {head} | {row} |")
    lines += [
        "",
        "`seconds`: all units of the model together (training + evaluation), on this machine.",
        "",
    ]
    if results.get("serving"):
        lines += serving_markdown(results["serving"])
    return "\n".join(lines)


def serving_markdown(serving: dict[str, Any]) -> list[str]:
    """Each servable model's cost to serve (``training.families.serving_cost``)."""
    lines = [
        "## Serving cost (mean ± std over the units)",
        "",
        "`model.onnx`: both heads' forests as exported; `loaded`: the resident memory an "
        "onnxruntime session of it adds, in a fresh process, as `gnet serve` measures a version "
        "(four versions must fit the default `GNET_MODEL_MEMORY_MB` of 384); `step`: the median "
        "streamed step on one core (fold the keyframe, read the features, one onnxruntime call, "
        "the segment decoder where there is one), timed inside the unit beside the other jobs.",
        "",
        "| model | model.onnx MB | loaded MB | four versions MB | step ms |",
        "|---|---|---|---|---|",
    ]
    for model, cost in serving.items():
        onnx, loaded, step = cost["model_onnx_mb"], cost["loaded_mb"], cost["step_ms"]
        lines.append(
            f"| {model} | {onnx['mean']:.1f} ± {onnx['std']:.1f} "
            f"| {loaded['mean']:.0f} ± {loaded['std']:.0f} | {4 * loaded['mean']:.0f} "
            f"| {step['mean']:.2f} ± {step['std']:.2f} |"
        )
    return [*lines, ""]


def _plot_early_curves(results: dict[str, Any], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    x = [100 * float(f) for f in FRACTIONS]
    for ax, head in zip(axes, HEADS, strict=True):
        for model, heads in results["models"].items():
            early = heads[head]["early"]
            mean = np.array([early[f]["mean"] for f in FRACTIONS])
            std = np.array([early[f]["std"] for f in FRACTIONS])
            ax.plot(x, mean, marker="o", label=model)
            ax.fill_between(x, mean - std, mean + std, alpha=0.12)
        ax.set(xlabel="% of the demo observed", title=head, ylim=(0, 102))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("demos right (%)")
    axes[1].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def robustness_markdown(results: dict[str, Any], robust: dict[str, Any]) -> str:
    lines = [
        "## Robustness (reported, not asserted): demo accuracy, recognition / prediction (%)",
        "",
        "`repeated`: every keyframe sent twice; `spurious`: one hallucinated object (a random "
        "class) touching a random real node in every keyframe; `no positions`: every node "
        "without its position; `rescaled`: every coordinate × 1000, shifted by 7; `flicker`: "
        "each touching edge dropped with probability 0.1 in each keyframe; `missed`: each "
        "node dropped with probability 0.05 in each keyframe, its edges with it. A model "
        "that reads no positions (temporal, gnet) answers `no positions` and `rescaled` as "
        "recorded by construction; — where a unit did not measure it.",
        "",
        "| model | as recorded | repeated | spurious | no positions | rescaled | flicker "
        "| missed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for model, conditions in robust.items():
        if not conditions:
            continue
        cells = [results["models"][model]] + [conditions.get(c) for c in PERTURBATIONS]
        row = ["—" if c is None else " / ".join(_cell(c[h]["demo"]) for h in HEADS) for c in cells]
        lines.append(f"| {model} | " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_cv_report(
    out: Path, results: dict[str, Any], confusion: dict[str, Any], robust: dict[str, Any]
) -> None:
    text = cv_markdown(results)
    if any(robust.values()):
        text += "\n" + robustness_markdown(results, robust)
    if any(results.get("streams", {}).values()):
        text += "\n" + streams_markdown(results["streams"])
        plot_timelines(out, confusion["classes"])
    (out / "results.md").write_text(text)
    _plot_early_curves(results, out / "early.png")
    for model, heads in confusion["models"].items():
        for head, matrix in heads.items():
            plot_confusion(
                np.array(matrix),
                confusion["classes"],
                f"{model}, {head}: demos over folds × seeds",
                out / f"confusion-{model}-{head}.png",
            )
