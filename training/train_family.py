"""``gnet train``'s one path: train any family on a dataset, write its report folder, and
publish it through one call.

Each family trains as it always did (its report and checkpoint writers are its own:
:func:`training.experiment.run` for gnet, :func:`training.temporal_experiment.run_temporal_training`
for temporal, :func:`training.families.chain.train_chain` for chain); what comes back is
one :class:`TrainedRun`, whose ``publish`` exports, gates and publishes it whichever family
it is. The families that choose nothing and cannot be served (wl, sec) train through the
:class:`~training.families.protocol.Family` protocol alone (fit, answers, describe).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from model_store import Manifest, Store
from training.data.dataset import Dataset
from training.experiment import Prepared, RunResult
from training.export import export_onnx
from training.parity import ParityReport
from training.publish import Exporter
from training.recipe import Recipe

Publish = Callable[[Any, str, str | None], tuple[Any, dict[str, Any]]]
"""(store, name, alias) -> (manifest, parity reports by graph)."""


@dataclass(frozen=True)
class TrainedRun:
    family: str
    out: Path
    """The report folder: report.md, metrics.json, plots (and a checkpoint for networks)."""
    publish: Publish


@dataclass(frozen=True)
class TrainRequest:
    """What ``gnet train`` asks for, whichever family."""

    dataset: str
    """``maniac``, ``msrc9`` or a path (as ``--dataset`` named it)."""
    source: Dataset | None
    """The dataset read (None: MSRC-9, drawn per seed by the gnet family)."""
    data_root: Path
    seed: int
    out: Path | None
    progress: bool
    recipe: Any
    """The family's recipe, the command line's overrides applied."""
    preset: str = "default"
    """The gnet family's preset (its default report folder names it)."""


def _gnet(request: TrainRequest) -> TrainedRun:
    from training.experiment import prepare, run

    data = prepare(
        request.source or request.dataset, request.data_root, request.recipe, request.seed
    )
    out = request.out or Path("runs") / f"{data.dataset}-{request.preset}-seed{request.seed}"
    result = run(data, request.recipe, request.seed, out=out, progress=request.progress)

    def publish(store: Any, name: str, alias: str | None) -> tuple[Any, dict[str, Any]]:
        return publish_run(
            store,
            name,
            data,
            result,
            request.recipe,
            request.seed,
            request.data_root,
            report_dir=out,
            alias=alias,
        )

    return TrainedRun("gnet", out, publish)


def _temporal(request: TrainRequest) -> TrainedRun:
    from training.temporal_experiment import publish_temporal, run_temporal_training

    assert request.source is not None
    out = request.out or Path("runs") / f"{request.source.name}-temporal-seed{request.seed}"
    trained = run_temporal_training(
        request.data_root,
        request.recipe,
        request.seed,
        out,
        progress=request.progress,
        dataset=request.source,
    )

    def publish(store: Any, name: str, alias: str | None) -> tuple[Any, dict[str, Any]]:
        return publish_temporal(store, name, trained, request.data_root, out, alias=alias)

    return TrainedRun("temporal", out, publish)


def _chain(request: TrainRequest) -> TrainedRun:
    from training.families.chain import publish_chain, train_chain

    assert request.source is not None
    kind = (
        "segments"
        if request.recipe.switch_cost is not None
        else "stream"
        if request.recipe.training_streams
        else "chain"
    )
    out = request.out or Path("runs") / f"{request.source.name}-{kind}-seed{request.seed}"
    trained, sequences, metrics = train_chain(
        request.data_root, request.recipe, request.seed, out, request.source
    )

    def publish(store: Any, name: str, alias: str | None) -> tuple[Any, dict[str, Any]]:
        return publish_chain(
            store,
            name,
            trained,
            sequences,
            metrics,
            request.data_root,
            out,
            alias=alias,
            dataset=request.source,
        )

    return TrainedRun(kind, out, publish)


def _through_protocol(name: str) -> Callable[[TrainRequest], TrainedRun]:
    """A family that chooses nothing on validation (wl, sec), trained through the
    :class:`~training.families.protocol.Family` protocol alone: fit on training and
    validation, answers on every split, the report of a sequence family. It has no
    ``exports``: publishing it is refused."""

    def trainer(request: TrainRequest) -> TrainedRun:
        import json
        import time

        from training.families import FAMILIES
        from training.families.protocol import single_graphs
        from training.report import plot_confusion
        from training.sequence_report import plot_confusions, sequence_report, split_metrics

        assert request.source is not None
        source = request.source
        splits = source.splits
        family = FAMILIES[name].build(source.vocabulary, {}, single_graphs(splits))
        started = time.perf_counter()
        trained = family.fit(splits, request.seed)
        seconds = time.perf_counter() - started
        fit_on = splits["training"] + splits["validation"]
        classes = source.classes
        metrics = {
            "dataset": source.name,
            "family": name,
            "seed": request.seed,
            "classes": classes,
            "model": family.describe(trained),
            "seconds": seconds,
            "fit_on": {"splits": ["training", "validation"], "demos": [d.name for d in fit_on]},
            "splits": {
                s: split_metrics(family.answers(trained, d), len(classes))
                for s, d in splits.items()
            },
        }
        out = request.out or Path("runs") / f"{source.name}-{name}-seed{request.seed}"
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        note = (
            f"Fit on the training and validation demos ({len(fit_on)}); it chooses nothing "
            "on validation, so its figures below are on demos it was fit on. Recognition "
            "only: the prediction rows repeat it."
        )
        (out / "report.md").write_text(sequence_report(metrics, f"{name} ({family.reads})", note))
        plot_confusions(metrics, out, plot_confusion)

        def publish(store: Any, name_: str, alias: str | None) -> tuple[Any, dict[str, Any]]:
            raise ValueError(f"--model {name} cannot be published (no ONNX graph)")

        return TrainedRun(name, out, publish)

    return trainer


def publish_run(
    store: Store,
    name: str,
    data: Prepared,
    result: RunResult,
    recipe: Recipe,
    seed: int,
    data_root: Path,
    report_dir: Path | None = None,
    alias: str | None = None,
    exporter: Exporter = export_onnx,
) -> tuple[Manifest, dict[str, ParityReport]]:
    """Export, gate and publish one trained GNet (family ``gnet``) through its family's
    :meth:`~training.families.gnet.GNetFamily.exports` (``seed``: the run's, kept in the
    signature the tests call; the record reads it off the trained model)."""
    from training.data.msrc9 import msrc9_vocabulary
    from training.families.gnet import GNetFamily
    from training.publish import publish_family

    # MSRC-9's graphs come without a Dataset here (its split is drawn per seed).
    vocabulary = data.source.vocabulary if data.source is not None else msrc9_vocabulary()
    publication = GNetFamily(vocabulary, recipe, graphs=data.heads == 1).publication(
        result.trained, [w.graph for w in data.windows["test"]]
    )
    return publish_family(
        store,
        name,
        publication,
        dataset=data.source or data.dataset,
        metrics=result.metrics,
        data_root=data_root,
        report_dir=report_dir,
        alias=alias,
        exporter=exporter,
    )


TRAINERS: dict[str, Callable[[TrainRequest], TrainedRun]] = {
    "gnet": _gnet,
    "temporal": _temporal,
    "chain": _chain,
    "stream": _chain,  # a chain model that lets go (training/families/stream.py)
    "segments": _chain,  # the stream model, compact, answering in segments (…/segments.py)
    "wl": _through_protocol("wl"),
    "sec": _through_protocol("sec"),
}
SERVABLE = ("gnet", "temporal", "chain", "stream", "segments")
SEQUENCES_ONLY = ("temporal", "chain", "stream", "segments", "wl", "sec")
"""Families ``gnet train`` trains on sequence datasets only (MSRC-9: ``gnet cv`` or
``gnet reproduce``)."""


def train_family(family: str, request: TrainRequest) -> TrainedRun:
    """Train ``family`` as ``request`` asks and write its report folder."""
    return TRAINERS[family](request)
