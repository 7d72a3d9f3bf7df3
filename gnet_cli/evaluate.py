"""``gnet evaluate``: score a stored version (or a running server) on labelled sequences.

The sequences are a folder (or ``.jsonl`` file) of the API's own JSON with
``source.action``, as ``gnet train --dataset PATH`` reads, but scored as one
set (no split needed). The answers come from :mod:`gnet_cli.scoring`, i.e.
from what the service runs; the figures are ``gnet train``'s
(:func:`training.temporal_experiment.split_metrics`: per keyframe, per demo,
class-balanced, early, and both confusion matrices, with their PNGs), under
``splits.data`` of ``metrics.json``. A sequence the model cannot read (an
object class or relation outside its spec) or whose action it does not know
is counted under ``mismatch`` and left out, or, with ``--strict``, stops the
run (exit 2).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from gnet_cli.scoring import Served


def _tag(text: str) -> tuple[str, int | None, str | None]:
    """``maniac``, ``maniac@3``, ``maniac:3`` or ``maniac:production``."""
    from model_store._names import Tag

    try:
        tag = Tag.parse(text.replace("@", ":", 1))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return tag.name, tag.version, tag.alias


def mismatch(served: Served, demos: list[Any]) -> tuple[list[Any], dict[str, Any]]:
    """The sequences the model can score, and counts of those it cannot (and why)."""
    labels, relations = set(served.object_labels), set(served.relations)
    actions = set(served.classes["recognition"])
    kept: list[Any] = []
    unknown_objects: dict[str, int] = {}
    unknown_relations: dict[str, int] = {}
    unknown_actions: dict[str, int] = {}
    for demo in demos:
        nodes = {n.label for k in demo.sequence.keyframes for n in k.nodes}
        edges = {e.relation for k in demo.sequence.keyframes for e in k.edges}
        bad_nodes = sorted(nodes - labels) if labels else []
        bad_edges = sorted(edges - relations) if relations else []
        for label in bad_nodes:
            unknown_objects[label] = unknown_objects.get(label, 0) + 1
        for relation in bad_edges:
            unknown_relations[relation] = unknown_relations.get(relation, 0) + 1
        if demo.label not in actions:
            unknown_actions[demo.label] = unknown_actions.get(demo.label, 0) + 1
        if not bad_nodes and not bad_edges and demo.label in actions:
            kept.append(demo)
    return kept, {
        "sequences": len(demos),
        "scored": len(kept),
        "unknown_object_classes": unknown_objects,
        "unknown_relations": unknown_relations,
        "unknown_actions": unknown_actions,
    }


def _evaluate(args: argparse.Namespace) -> int:
    from gnet_cli import scoring
    from training.data.declared import DECLARATION, read_declaration
    from training.data.folder import read_sequences
    from training.demo_answers import HEADS, sequence_answers
    from training.report import plot_confusion
    from training.sequence_report import plot_confusions, split_metrics

    folder = args.data if args.data.is_dir() else args.data.parent
    # The declaration is read for its checks only; the vocabulary that matters is the model's.
    read = read_sequences(args.data, read_declaration(folder / DECLARATION))
    demos = [d for _, d in read]
    name, version, alias = args.model
    from model_store import NotFoundError, open_store

    try:
        if args.url:
            key = args.api_key or os.environ.get("GNET_API_KEY")
            served = scoring.over_http(args.url, name, version, alias, key)
        else:
            served = scoring.offline(open_store(args.store), name, version, alias)
    except (NotFoundError, LookupError) as error:  # a model, version or alias not there
        print(f"gnet evaluate: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    kept, counts = mismatch(served, demos)
    where = f"{served.name}:{served.version}"
    if counts["scored"] < counts["sequences"]:
        line = (
            f"{args.data}: {counts['sequences'] - counts['scored']} of {counts['sequences']} "
            f"sequences outside {where}'s vocabulary: object classes "
            f"{counts['unknown_object_classes']}, relations {counts['unknown_relations']}, "
            f"actions {counts['unknown_actions']}"
        )
        if args.strict or not kept:
            print(f"gnet evaluate: error: {line}", file=sys.stderr)
            return 2
        print(f"gnet evaluate: {line}; scoring the other {len(kept)}", file=sys.stderr)
    classes = served.classes["recognition"]
    answers, listed = [], {}
    for demo in kept:
        try:
            steps = served.answer(demo.sequence)
        except LookupError as error:  # the server went away, or refused a request
            print(f"gnet evaluate: error: {' '.join(str(error).split())}", file=sys.stderr)
            return 2
        heads = {h: steps[h] for h in HEADS}
        answers.append(sequence_answers(demo.name, classes.index(demo.label), heads))
        listed[demo.name] = {
            "action": demo.label,
            **{h: [classes[int(i)] for i in steps[h]] for h in HEADS},
        }
        segments = scoring.segments_of(steps, classes)
        if segments is not None:  # a model answering in segments: what it declared
            listed[demo.name]["segments"] = segments
    metrics: dict[str, Any] = {
        "model": where,
        "family": served.family,
        "through": args.url or "onnxruntime (service.runtime.load_model)",
        "data": str(args.data),
        "classes": classes,
        "mismatch": counts,
        "splits": {"data": split_metrics(answers, len(classes))},
    }
    out: Path = args.out or Path("runs") / f"evaluate-{served.name}-{served.version}"
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "answers.json").write_text(json.dumps(listed, indent=2) + "\n")
    plot_confusions(metrics, out, plot_confusion)
    for head, m in metrics["splits"]["data"].items():
        cells = ", ".join(
            f"{k} {100 * m[k]:.1f}" for k in ("window", "window_balanced", "demo", "demo_balanced")
        )
        print(f"{where} on {len(kept)} sequences, {head}: {cells}")
    print(f"metrics and confusion matrices: {out}")
    return 0


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    evaluate = commands.add_parser(
        "evaluate", help="score a stored version, or a running server, on labelled sequences"
    )
    evaluate.add_argument(
        "--model", type=_tag, required=True, help="maniac, maniac@3, maniac:3 or maniac:production"
    )
    evaluate.add_argument(
        "--data", type=Path, required=True, help="folder or .jsonl of sequences with source.action"
    )
    evaluate.add_argument(
        "--store", default=None, help="store folder or s3://bucket/prefix (default $GNET_STORE)"
    )
    evaluate.add_argument(
        "--url", help="score a running server over its API instead, e.g. http://…"
    )
    evaluate.add_argument("--api-key", help="with --url: sent as X-API-Key (default $GNET_API_KEY)")
    evaluate.add_argument("--out", type=Path, help="report folder (metrics.json, PNGs)")
    evaluate.add_argument(
        "--strict", action="store_true", help="stop (exit 2) on any vocabulary mismatch"
    )
    evaluate.set_defaults(handler=_evaluate)
