"""Where ``gnet cv``'s units run: here one after another, in local processes, or on Dask.

A unit (family × fold × seed) reads only its fold's demos and its seed, so units are
independent and their answers do not depend on where or in which order they ran; the
caller writes each record as it arrives and summarises from the files in a fixed order.

* serial (``jobs=1``): in this process, as ``gnet cv`` always ran;
* ``jobs=N``: N spawned processes (a fresh interpreter each: no forked torch state);
* ``scheduler="tcp://HOST:PORT"``: a Dask distributed cluster. The folds are scattered to
  the workers once, each unit is one task named after the unit.

A unit that raises is reported by name (:class:`UnitsFailed`) after every other unit ran.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

from training.data.dataset import Vocabulary
from training.folds import Fold


@dataclass(frozen=True)
class Unit:
    model: str
    fold: int
    seed: int
    options: dict[str, Any]

    @property
    def name(self) -> str:
        return f"{self.model} fold {self.fold} seed {self.seed}"


@dataclass(frozen=True)
class Context:
    """What every unit reads: the folds (their demos) and the dataset's vocabulary."""

    folds: Sequence[Fold]
    vocabulary: Vocabulary | None


class UnitsFailed(Exception):
    def __init__(self, failures: list[tuple[Unit, str]]) -> None:
        super().__init__("; ".join(f"{u.name}: {why}" for u, why in failures))
        self.failures = failures


Record = dict[str, Any]
Done = Callable[[Unit, Record], None]


def execute(context: Context, unit: Unit) -> Record:
    """Train, choose and answer one unit: its record as ``DIR/units/…`` holds it."""
    from training.data.dataset import maniac_vocabulary
    from training.families import FAMILIES
    from training.families.protocol import keyframe_answers, single_graphs, unit_answers
    from training.streams.chained import unit_streams
    from training.streams.scoring import stream_records

    started = time.perf_counter()
    splits = context.folds[unit.fold].as_splits()
    vocabulary = context.vocabulary or maniac_vocabulary()
    family = FAMILIES[unit.model].build(vocabulary, unit.options, single_graphs(splits))
    trained = family.fit(splits, unit.seed)
    answers = unit_answers(family, trained, splits["test"], unit.seed)
    streams: dict[str, Any] = {}
    if not single_graphs(splits):  # one-graph "sequences" (MSRC-9) make no stream
        test = splits["test"]
        made = unit_streams(test, unit.fold, unit.seed, vocabulary.hand_labels)
        answered = {k: keyframe_answers(family, trained, v) for k, v in made.items()}
        kept = {k: v for k, v in answered.items() if v is not None}
        streams = stream_records(made, kept, list(vocabulary.actions))
    seconds = time.perf_counter() - started
    # What serving it costs, where the family can say (timed apart from ``seconds``).
    cost = getattr(family, "serving_cost", None)
    return {
        "model": unit.model,
        "fold": unit.fold,
        "seed": unit.seed,
        "seconds": seconds,
        "serving": None if cost is None else cost(trained, splits["test"]),
        "options": unit.options,
        "demos": [a.to_dict() for a in answers["clean"]],
        "robustness": {k: [a.to_dict() for a in v] for k, v in answers.items() if k != "clean"},
        "streams": streams,
    }


def _why(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"


def run_units(
    context: Context,
    units: Sequence[Unit],
    done: Done,
    jobs: int = 1,
    scheduler: str | None = None,
    tick: Callable[[Unit], None] = lambda unit: None,
) -> None:
    """Run every unit, ``done(unit, record)`` as each finishes; raise :class:`UnitsFailed`
    naming the units that raised, once the others have finished."""
    failures: list[tuple[Unit, str]] = []
    if scheduler is not None:
        outcomes = _on_dask(context, units, scheduler)
    elif jobs > 1:
        outcomes = _in_processes(context, units, jobs)
    else:
        outcomes = _here(context, units)
    for unit, record, error in outcomes:
        tick(unit)
        if error is not None:
            failures.append((unit, error))
        else:
            assert record is not None
            done(unit, record)
    if failures:
        raise UnitsFailed(failures)


Outcome = tuple[Unit, Record | None, str | None]


def _here(context: Context, units: Sequence[Unit]) -> Iterator[Outcome]:
    for unit in units:
        try:
            yield unit, execute(context, unit), None
        except Exception as error:  # reported by name; the other units still run
            yield unit, None, _why(error)


_CONTEXT: Context | None = None


def _install(context: Context) -> None:
    global _CONTEXT
    _CONTEXT = context


def _execute_installed(unit: Unit) -> Record:
    assert _CONTEXT is not None, "the worker was started without the folds"
    return execute(_CONTEXT, unit)


def _in_processes(context: Context, units: Sequence[Unit], jobs: int) -> Iterator[Outcome]:
    # The folds travel once per process (initargs), not once per unit.
    with ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=get_context("spawn"),
        initializer=_install,
        initargs=(context,),
    ) as pool:
        futures: dict[Future[Record], Unit] = {
            pool.submit(_execute_installed, unit): unit for unit in units
        }
        for future in as_completed(futures):
            unit = futures[future]
            error = future.exception()
            yield unit, None if error else future.result(), None if error is None else _why(error)


def _on_dask(context: Context, units: Sequence[Unit], scheduler: str) -> Iterator[Outcome]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    run = uuid.uuid4().hex[:8]  # two runs on one cluster never share a task's key
    with Client(scheduler, timeout="10s") as client:
        shared = client.scatter(context, broadcast=True)
        futures = {
            client.submit(
                execute, shared, unit, key=f"gnet-cv-{run}-{unit.model}-f{unit.fold}-s{unit.seed}"
            ): unit
            for unit in units
        }
        for future in dask_completed(futures):
            unit = futures[future]
            if future.status == "error":
                yield unit, None, _why(future.exception())
            else:
                yield unit, future.result(), None
