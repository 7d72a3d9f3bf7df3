"""``gnet train``, ``gnet reproduce`` and ``gnet export-demo``.

Handlers import the training stack when they run, not when the parser is
built, so that ``gnet --help`` and the serving commands stay light.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from training.cli_args import (
    FOLDS,
    POSITIVE,
    RATE,
    SEED,
    WEIGHT,
    dataset,
    integer,
    scheduler_address,
)
from training.export_demo import register as register_export_demo
from training.paths import data_dir
from training.recipe import PRESETS


def _add_data_dir(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="dataset root (default: $GNET_DATA_DIR, else ../shared/datasets)",
    )


def _sequences(args: argparse.Namespace, graphs: bool = False) -> Any:
    """The dataset ``--dataset`` names, read and checked. MSRC-9 is None unless ``graphs``
    (``gnet cv`` folds it as a dataset of one-keyframe sequences; ``gnet train`` and
    ``gnet reproduce`` keep the paper's random split of it).

    A folder's refusal is a ``DatasetError`` naming the file and field: ``gnet`` prints it on
    one line and exits 2, before anything is trained.
    """
    from training.data.sources import open_dataset

    if args.dataset == "msrc9" and not graphs:
        return None
    return open_dataset(args.dataset, args.data_dir or data_dir())


def _recipe(args: argparse.Namespace) -> Any:
    from training.recipe import recipe_for

    # A folder of sequences trains with MANIAC's recipe: it is the same kind of data.
    kind = "msrc9" if args.dataset == "msrc9" else "maniac"
    return recipe_for(kind, args.preset).with_overrides(
        epochs=args.epochs,
        lr=args.lr,
        batch_size=args.batch_size,
        kl_weight=args.kl_weight,
        typed_edges=False if args.untyped_edges else None,
        temporal_edges=False if args.no_temporal_edges else None,
    )


def _family_recipe(args: argparse.Namespace) -> Any:
    """The recipe of ``--model``, the command line's overrides applied."""
    if args.model == "temporal":
        from training.train_temporal import TEMPORAL_DEFAULT

        return TEMPORAL_DEFAULT.with_overrides(
            epochs=args.epochs, lr=args.lr, batch_size=args.batch_size
        )
    if args.model in ("chain", "stream", "segments"):
        from training.families.chain import CHAIN_DEFAULT
        from training.families.segments import SEGMENT_OPTIONS
        from training.families.stream import STREAM_OPTIONS

        # The stream model is a chain model that lets go (training/families/stream.py), the
        # segment model a compact stream model answering in segments (…/segments.py).
        options = {"stream": STREAM_OPTIONS, "segments": SEGMENT_OPTIONS}.get(args.model, {})
        return CHAIN_DEFAULT.with_overrides(**options).with_overrides(trees=args.trees)
    return _recipe(args)


def _train(args: argparse.Namespace) -> int:
    """``gnet train``: one path for every family (:mod:`training.train_family`)."""
    from training.train_family import SEQUENCES_ONLY, SERVABLE, TrainRequest, train_family

    if args.alias and not args.publish:
        print("--alias needs --publish NAME", file=sys.stderr)
        return 2
    if args.publish and args.model not in SERVABLE:
        print(f"--publish: --model {args.model} cannot be served (no ONNX graph)", file=sys.stderr)
        return 2
    if args.model in SEQUENCES_ONLY and args.dataset == "msrc9":
        print(
            f"--model {args.model} trains on sequences (--dataset maniac or a folder), "
            "not on MSRC-9's single graphs",
            file=sys.stderr,
        )
        return 2
    request = TrainRequest(
        dataset=args.dataset,
        source=_sequences(args),
        data_root=args.data_dir or data_dir(),
        seed=args.seed,
        out=args.out,
        progress=not args.no_progress,
        recipe=_family_recipe(args),
        preset=args.preset,
    )
    # A DatasetError is answered by gnet's own handler: one line, exit 2, for every family.
    run = train_family(args.model, request)
    print((run.out / "report.md").read_text())
    print(f"report: {run.out}")
    if args.publish:
        from model_store import open_store

        store = open_store(args.store)
        manifest, parity = run.publish(store, args.publish, args.alias)
        _print_published(manifest, store, args.alias, parity)
    return 0


def _print_published(manifest: Any, store: Any, alias: str | None, parity: dict[str, Any]) -> None:
    where = f" as {alias}" if alias else ""
    gates = ", ".join(
        f"{key} on {r.windows} rows: max |Δ| {r.max_abs_diff:.1e}, "
        f"argmax agreement {100 * r.argmax_agreement:.1f} %"
        for key, r in parity.items()
    )
    print(f"published {manifest.name}:{manifest.version}{where} to {store.url} ({gates})")


def _reproduce(args: argparse.Namespace) -> int:
    from training.reproduce import reproduce

    source = _sequences(args) if args.dataset not in ("maniac", "msrc9") else None
    reproduce(
        dataset=source.name if source is not None else args.dataset,
        source=source,
        seeds=list(range(args.seeds)),
        out=args.out,
        preset=args.preset,
        data_root=args.data_dir or data_dir(),
        folds=args.folds,
        progress=not args.no_progress,
    )
    print((args.out / "results.md").read_text())
    return 0


def _cv(args: argparse.Namespace) -> int:
    from training.cv import cross_validate
    from training.cv_units import UnitsFailed
    from training.data.errors import DatasetError
    from training.data.folder import check_folds
    from training.families import MODELS

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    unknown = [m for m in models if m not in MODELS]
    if not models or unknown:
        print(
            f"--models: unknown {unknown or 'empty list'}; choose from {','.join(MODELS)}",
            file=sys.stderr,
        )
        return 2
    model_seeds: dict[str, int] = {}
    for item in args.model_seeds or []:
        name, _, count = item.partition("=")
        if name not in models or not count.isdigit() or int(count) < 1:
            print(
                f"--model-seeds: expected MODEL=N for a listed model, got {item!r}", file=sys.stderr
            )
            return 2
        model_seeds[name] = int(count)
    options: dict[str, dict[str, Any]] = {}
    if args.epochs is not None:
        options = {"temporal": {"epochs": args.epochs}, "gnet": {"epochs": args.epochs}}
    if args.trees is not None:
        options.update(
            {m: {"trees": args.trees} for m in ("chain", "chain-roles", "stream", "segments")}
        )
    source = _sequences(args, graphs=True)
    if source.test_folds is not None:
        declared = len(source.test_folds)
        if args.folds not in (None, declared):
            print(
                f"--folds: {source.name} declares its {declared} test folds (dataset.json "
                "folds, or source.group); leave --folds out",
                file=sys.stderr,
            )
            return 2
        folds = declared
    else:
        folds = args.folds or source.folds or 5
        check_folds(source, folds)  # refused before any unit is trained
    try:
        cross_validate(
            models,
            folds,
            args.seeds,
            args.out,
            args.data_dir or data_dir(),
            options=options,
            progress=not args.no_progress,
            model_seeds=model_seeds,
            # MANIAC by name runs exactly as before; a folder (MANIAC exported too) its own way.
            dataset=None if args.dataset == "maniac" else source,
            jobs=args.jobs,
            scheduler=args.scheduler,
        )
    except OSError as error:
        if args.scheduler is None:
            raise
        # Dask's Client: no scheduler there (a timeout is an OSError too).
        print(f"gnet cv: --scheduler {args.scheduler}: {error}", file=sys.stderr)
        return 2
    except UnitsFailed as failed:
        # The other units are on disk: a rerun resumes with the failed ones only.
        for unit, why in failed.failures:
            print(f"gnet cv: unit {unit.name} failed: {why}", file=sys.stderr)
        return 1
    except (DatasetError, ValueError) as error:
        print(f"gnet cv: {error}", file=sys.stderr)
        return 2
    print((args.out / "results.md").read_text())
    return 0


def _add_recipe_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--dataset",
        type=dataset(),
        default="maniac",
        help="maniac, msrc9, or a folder (or .jsonl file) of sequence JSON with source.action",
    )
    parser.add_argument(
        "--preset",
        choices=PRESETS,
        default="default",
        help="'paper' reproduces the published settings",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_data_dir(parser)


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    train = commands.add_parser("train", help="train one model and write its report folder")
    _add_recipe_options(train)
    train.add_argument(
        "--model",
        choices=("gnet", "temporal", "chain", "stream", "segments", "wl", "sec"),
        default="gnet",
        help="gnet: the windowed GNet (default recipe); temporal: the sequence model; "
        "chain: the event-chain model (trees over role events); stream: the chain model "
        "that lets go; segments: a compact stream model answering in segments; wl, sec: the "
        "baselines "
        "(fit on training + validation, not servable)",
    )
    train.add_argument("--trees", type=POSITIVE, help="trees per head of a chain model")
    train.add_argument("--seed", type=SEED, default=0)
    train.add_argument(
        "--out",
        type=Path,
        default=None,
        help="report folder (default runs/<dataset>-<preset>-seed<seed>)",
    )
    train.add_argument("--epochs", type=POSITIVE)
    train.add_argument("--lr", type=RATE)
    train.add_argument("--batch-size", type=POSITIVE)
    train.add_argument("--kl-weight", type=WEIGHT, help="weight of the VGAE KL term (0 = off)")
    train.add_argument(
        "--untyped-edges", action="store_true", help="one weight for all edge types, as the paper"
    )
    train.add_argument("--no-temporal-edges", action="store_true")
    train.add_argument(
        "--publish", metavar="NAME", help="export to ONNX and publish to the store as NAME"
    )
    train.add_argument("--alias", help="point this alias (e.g. production) at the new version")
    train.add_argument(
        "--store", default=None, help="store folder or s3://bucket/prefix (default $GNET_STORE)"
    )
    train.set_defaults(handler=_train)

    reproduce = commands.add_parser(
        "reproduce", help="train over several seeds and tabulate against the paper"
    )
    _add_recipe_options(reproduce)
    reproduce.add_argument("--seeds", type=POSITIVE, default=5, help="seeds 0 … N-1")
    reproduce.add_argument("--out", type=Path, required=True)
    reproduce.add_argument(
        "--folds", type=integer(2, "0"), default=10, help="MSRC-9 cross-validation folds (0 = skip)"
    )
    reproduce.set_defaults(handler=_reproduce)

    cv = commands.add_parser(
        "cv", help="leave-demos-out cross-validation of several models on every MANIAC demo"
    )
    cv.add_argument(
        "--dataset",
        type=dataset(),
        default="maniac",
        help="maniac, msrc9 (each graph a one-keyframe sequence), or a folder (or .jsonl "
        "file) of sequence JSON with source.action",
    )
    cv.add_argument("--models", default="chain,temporal,gnet,wl,sec", help="comma-separated")
    cv.add_argument("--trees", type=POSITIVE, help="override the trees of chain models")
    cv.add_argument(
        "--folds", type=FOLDS, default=None, help="default: dataset.json's folds, else 5"
    )
    cv.add_argument("--seeds", type=POSITIVE, default=3, help="seeds 0 … N-1 per fold")
    cv.add_argument("--out", type=Path, required=True, help="results folder (resumable)")
    cv.add_argument("--epochs", type=POSITIVE, help="override the epochs of temporal and gnet")
    cv.add_argument(
        "--model-seeds",
        nargs="*",
        metavar="MODEL=N",
        help="fewer seeds for some models, e.g. gnet=1 (a slow baseline)",
    )
    where = cv.add_mutually_exclusive_group()
    where.add_argument(
        "--jobs", type=POSITIVE, default=1, help="units run in N local processes (default 1)"
    )
    where.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        type=scheduler_address,
        help="run the units on this Dask distributed scheduler's workers",
    )
    cv.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_data_dir(cv)
    cv.set_defaults(handler=_cv)

    register_export_demo(commands)
