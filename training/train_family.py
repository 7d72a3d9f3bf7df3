"""``gnet train``'s one path: train any family on a dataset, write its report folder, and
publish it through one call.

Each family trains as it always did (its report and checkpoint writers are its own:
:func:`training.experiment.run` for gnet, :func:`training.temporal_experiment.run_temporal_training`
for temporal, :func:`training.families.chain.train_chain` for chain); what comes back is
one :class:`TrainedRun`, whose :meth:`TrainedRun.publish` exports, gates and publishes it
whichever family it is. A family that cannot be served (wl, sec) has no entry here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from training.data.dataset import Dataset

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
    from training.publish import publish_run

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
    out = request.out or Path("runs") / f"{request.source.name}-chain-seed{request.seed}"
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

    return TrainedRun("chain", out, publish)


TRAINERS: dict[str, Callable[[TrainRequest], TrainedRun]] = {
    "gnet": _gnet,
    "temporal": _temporal,
    "chain": _chain,
}
SEQUENCES_ONLY = ("temporal", "chain")
"""Families that read sequences of keyframes, not MSRC-9's single graphs."""


def train_family(family: str, request: TrainRequest) -> TrainedRun:
    """Train ``family`` as ``request`` asks and write its report folder."""
    return TRAINERS[family](request)
