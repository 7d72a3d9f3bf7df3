"""``results.md``: the reproduction's figures as tables, the paper's beside them."""

from __future__ import annotations

from typing import Any


def _cell(summary: dict[str, Any] | None) -> str:
    if summary is None:
        return "—"
    return f"{summary['mean']:.2f} ± {summary['std']:.2f}"


def results_markdown(results: dict[str, Any]) -> str:
    dataset, paper = results["dataset"], results["paper"]
    seeds = results["seeds"]
    lines = [
        f"# GNet reproduction on {dataset} ({results['preset']} recipe)",
        "",
        f"Mean ± sample standard deviation over {len(seeds)} seed(s) {seeds}, in %. "
        "Window accuracy is the paper's metric; class-balanced is the mean per-class recall; "
        "demo is the majority vote over each sequence's windows.",
        "",
        "| model | head | split | window acc. | class-balanced | demo | paper |",
        "|---|---|---|---|---|---|---|",
    ]
    tables = [("GNet", results), ("WL subtree + SVM", results["baseline_wl"])]
    if "temporal" in results:
        tables.append(("Temporal GNet (per keyframe; demo = last step)", results["temporal"]))
    if "chain" in results:
        tables.append(("Event-chain model (per keyframe; demo = last keyframe)", results["chain"]))
    for name, table in tables:
        for key in ("val", "test"):
            for head, s in table[key].items():
                published = paper.get(head, {}).get(key) if name == "GNet" else None
                lines.append(
                    f"| {name} | {head} | {key} | {_cell(s)} | {_cell(s['balanced'])} | "
                    f"{_cell(s['demo'])} | {published if published is not None else '—'} |"
                )
    others = {k: v for k, v in paper.items() if k not in ("recognition", "prediction")}
    if others:
        published = ", ".join(f"{k} {v['test']}" for k, v in others.items())
        lines += ["", f"Other published test figures: {published}."]
    cv = results.get("cross_validation")
    if cv:
        lines += [
            "",
            f"## Stratified {cv['folds']}-fold cross-validation, repeated {cv['repeats']}×",
            "",
            "| model | mean over all folds | std over folds | mean of per-repeat means |",
            "|---|---|---|---|",
        ]
        for name, key in (("GNet", "gnet"), ("WL subtree + SVM", "baseline_wl")):
            s = cv[key]
            lines.append(f"| {name} | {s['mean']:.2f} | {s['std']:.2f} | {_cell(s['per_seed'])} |")
        lines.append(f"\nGNet − WL: {cv['gnet']['mean'] - cv['baseline_wl']['mean']:+.2f} points.")
    early = results.get("early_prediction")
    if early:
        fractions = [p["fraction"] for p in next(iter(early.values()))]
        lines += [
            "",
            "## Early prediction: test demos right (%) after observing a fraction of each",
            "",
            "| head | " + " | ".join(f"{round(100 * f)} %" for f in fractions) + " |",
            "|---" * (len(fractions) + 1) + "|",
        ]
        for head, curve in early.items():
            lines.append(f"| {head} | " + " | ".join(f"{p['mean']:.0f}" for p in curve) + " |")
    seconds = results["train_seconds"]
    lines += [
        "",
        f"Training time per run: {seconds['mean']:.1f} ± {seconds['std']:.1f} s; "
        f"to the best validation epoch: {results['seconds_to_best']['mean']:.1f} s. "
        f"Whole reproduction: {results['wall_seconds']:.0f} s.",
    ]
    return "\n".join(lines) + "\n"
