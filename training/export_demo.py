"""``gnet export-demo``: MANIAC demos as the API's request JSON, one file each with ``--all``.

Each file is a :class:`scene_graph.Sequence` with its ``source`` (dataset, demo,
split, action, keyframe ids): what the service's ``/demo`` page shows, and,
with the ``dataset.json`` that ``--all`` writes beside them, a folder dataset
that ``gnet train --dataset FOLDER`` trains on exactly as on ``--dataset maniac``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from training.paths import data_dir


def _export_demo(args: argparse.Namespace) -> int:
    from scene_graph import Sequence, Source
    from training.data.dataset import maniac_vocabulary
    from training.data.maniac import load_maniac

    splits = load_maniac(args.data_dir or data_dir())
    if args.streams:
        return _export_streams(splits["test"], args.streams, args.out)
    demos = [d for split in splits.values() for d in split]
    by_name = {d.name.lower(): d for d in demos}
    if args.all:
        chosen = demos
    else:
        missing = [n for n in args.names if n.lower() not in by_name]
        if missing or not args.names:
            print(
                f"unknown demo(s) {missing}; choose from e.g. {sorted(by_name)[:4]} …"
                if missing
                else "name at least one demo, or pass --all",
                file=sys.stderr,
            )
            return 2
        chosen = [by_name[n.lower()] for n in args.names]
    several = len(chosen) > 1 or args.all
    if several:
        args.out.mkdir(parents=True, exist_ok=True)
    if args.all:
        # The declaration makes the folder a dataset that trains as --dataset maniac does:
        # MANIAC's whole vocabulary (not only the labels its demos happen to use).
        declaration = {"name": "maniac", **maniac_vocabulary().to_dict()}
        (args.out / "dataset.json").write_text(json.dumps(declaration, indent=2) + "\n")
    for demo in chosen:
        # The source rides along (the models ignore it): the demo page names the true
        # action from it and finds each keyframe's image by its recorded id.
        source = Source(
            dataset="maniac",
            demo=demo.name,
            split=demo.split,
            action=demo.label,
            keyframe_ids=list(demo.keyframe_ids),
        )
        sequence = Sequence(keyframes=demo.sequence.keyframes, source=source)
        body = sequence.model_dump(mode="json")
        text = json.dumps(body, indent=2 if args.pretty else None) + "\n"
        target = args.out / f"{demo.name}.json" if several else args.out
        if str(target) == "-":
            sys.stdout.write(text)
        else:
            target.write_text(text)
            print(f"{target}: {demo.label}, {len(body['keyframes'])} keyframes ({demo.split})")
    return 0


def _export_streams(test: list, count: int, out: Path) -> int:
    """``count`` streams of each boundary kind made of the fixed split's test demos (seed 0):
    what the demo page plays as a robot's continuous stream."""
    import numpy as np

    from training.data.dataset import maniac_vocabulary
    from training.streams.chained import BOUNDARIES, make_streams

    out.mkdir(parents=True, exist_ok=True)
    hands = maniac_vocabulary().hand_labels
    for k, boundary in enumerate(BOUNDARIES):
        for stream in make_streams(test, boundary, count, np.random.default_rng([0, k]), hands):
            target = out / f"stream-{stream.name}.json"
            target.write_text(json.dumps(stream.sequence.model_dump(mode="json")) + "\n")
            segments = stream.sequence.source.segments if stream.sequence.source else []
            actions = " → ".join(s.action for s in segments or [])
            print(f"{target}: {actions}, {len(stream.labels)} keyframes")
    return 0


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    export = commands.add_parser(
        "export-demo", help="write MANIAC demos as request JSON for the service"
    )
    export.add_argument("names", nargs="*", help="demo names, e.g. Chopping_01")
    export.add_argument("--all", action="store_true", help="every demo, one file each")
    export.add_argument(
        "--streams",
        type=int,
        default=0,
        metavar="N",
        help="instead: N streams of each kind (cut, carried) chained from the test demos",
    )
    export.add_argument(
        "--out",
        type=Path,
        required=True,
        help="file (or '-' for stdout); a folder with several demos",
    )
    export.add_argument("--pretty", action="store_true")
    export.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="dataset root (default: $GNET_DATA_DIR, else ../shared/datasets)",
    )
    export.set_defaults(handler=_export_demo)
