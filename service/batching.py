"""The one predict path: concurrent requests of one model version run as one batch.

Under load, a single-window request spent two thirds of its time in the
model path (featurize, onnxruntime, the worker-thread handoff) and eight
requests in eight worker threads fought over the GIL
(``benchmarks/README.md``). So concurrent work for one model version is
queued here and run together: ``/predict`` windows (featurized as their
request arrives), a stateful family's whole ``/predict`` sequences (folded and
read together in the batch's thread) and sequence steps (prepared by the
model's predictor) each have a queue per loaded version; the queued items go through onnxruntime
(``GNET_ORT_CHUNK`` windows a call) in a worker thread, and each caller gets
its row back. ``/predict/batch`` runs its instances as one such call.

At most one batch per queue is in flight: while it runs, new items queue and
go out as the next batch the moment it returns (up to
``GNET_MICRO_BATCH_MAX``). With no batch in flight the first item waits at
most ``GNET_MICRO_BATCH_WAIT_MS`` for company (0: it goes at once). With
micro-batching off (``GNET_MICRO_BATCH=false``) every item is a batch of one,
run at once — the same code, the same checks. The output check (finite
probabilities) lives here and only here: a non-finite row fails its own
caller with :class:`~service.failures.NonFiniteOutput` (the predictors raise
the same class when a whole call's output is not finite).

The queues are bounded (``GNET_MICRO_BATCH_QUEUE`` items waiting per queue, and
as many one-off calls waiting for a batch thread): one more is shed at once
with :class:`~service.failures.Overloaded` (503 and ``Retry-After``) rather
than left to grow memory and latency without end.
"""

from __future__ import annotations

import asyncio
import weakref
from collections.abc import Callable
from collections.abc import Sequence as SequenceOf
from concurrent.futures import ThreadPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import numpy as np
from prometheus_client import Counter

from scene_graph import GraphArrays, Sequence, featurize_last_window
from scene_graph.contract import GRAPH_INPUTS, HEAD_OUTPUTS
from service.failures import NonFiniteOutput, Overloaded
from service.predictors import Predictor, PreparedStep, StepResult
from service.runtime import LoadedModel

Row = dict[str, np.ndarray]  # head → probabilities [C] of one window
T = TypeVar("T")
R = TypeVar("R")
Runner = Callable[[list[T]], list[R | Exception]]


def non_finite(model: LoadedModel) -> NonFiniteOutput:
    return NonFiniteOutput(
        f"{model.name}:{model.version} gave non-finite output for these inputs",
        field="inputs",
    )


def finite_rows(model: LoadedModel, probabilities: dict[str, np.ndarray]) -> list[Row | Exception]:
    """Head → [B, C] split into B rows; a row with a non-finite value is an error."""
    finite = np.logical_and.reduce([np.isfinite(p).all(axis=1) for p in probabilities.values()])
    return [
        {head: p[i] for head, p in probabilities.items()} if finite[i] else non_finite(model)
        for i in range(len(finite))
    ]


def run_together(model: LoadedModel, graphs: SequenceOf[GraphArrays]) -> list[Row | Exception]:
    """The stacked windows through onnxruntime; a row (or an error) per window."""
    return finite_rows(model, model.predict_windows(graphs, check=False))


def run_steps(
    model: LoadedModel, predictor: Predictor, steps: list[PreparedStep]
) -> list[StepResult | Exception]:
    """Prepared steps of several sequences through the predictor; a result (or error) each.

    A predictor refuses a whole batch whose output is not finite; the steps then
    run one by one, so that only the offending sequence hears of it.
    """
    try:
        results = predictor.run(steps)
    except NonFiniteOutput:
        if len(steps) == 1:
            return [non_finite(model)]
        return [row for step in steps for row in run_steps(model, predictor, [step])]
    return [
        r if all(np.isfinite(p).all() for p in r.probabilities.values()) else non_finite(model)
        for r in results
    ]


def run_sequences(
    model: LoadedModel, sequences: SequenceOf[Sequence]
) -> list[dict[str, np.ndarray] | Exception]:
    """Whole sequences of separate requests through one call of the predictor: head →
    [1, C] each (the answer after its last keyframe). A call that fails (a bad keyframe,
    a non-finite row) is run again sequence by sequence, so that only the offending
    request hears of it, with its own field path."""
    try:
        together = model.predict_sequences(sequences)
    except Exception as error:
        if len(sequences) == 1:
            return [error]
        return [row for sequence in sequences for row in run_sequences(model, [sequence])]
    return [{head: p[i : i + 1] for head, p in together.items()} for i in range(len(sequences))]


@dataclass(eq=False)
class _Queue(Generic[T, R]):
    """The waiting items of one queue, and whether a batch is out."""

    run: Runner[T, R]
    waiting: list[tuple[T, asyncio.Future[R]]] = field(default_factory=list)
    running: bool = False
    timer: asyncio.TimerHandle | None = None


class MicroBatcher:
    """Queues per loaded model version (dropped with the version on a reload)."""

    def __init__(
        self,
        max_batch: int,
        wait_s: float,
        enabled: bool = True,
        max_queue: int = 256,
        model_calls: Counter | None = None,
        admitted: Callable[[], str | None] = lambda: None,
        waiting: Callable[[], AbstractContextManager[None]] = nullcontext,
    ) -> None:
        self.enabled = enabled
        # gnet_model_calls_total{admitted}: every model call is counted by whether it runs
        # inside an admitted request (service/dataplane/admission.py); a transport that
        # reached the predictor around admission shows as admitted="false".
        self.model_calls = model_calls
        self.admitted = admitted  # the caller of the admitted request running, if any
        self.waiting = waiting  # lends the request's turn while it waits for its batch
        self.max_queue = max_queue
        self._calls_waiting = 0
        self.max_batch = max_batch if enabled else 1
        self.wait_s = wait_s
        # Its own threads and the loop's own executor call, not anyio's to_thread: a
        # round trip measured 21 µs against 105 µs under uvloop (benchmarks/README.md).
        self._threads = ThreadPoolExecutor(max_workers=4, thread_name_prefix="gnet-batch")
        self._queues: weakref.WeakKeyDictionary[LoadedModel, dict[str, _Queue[Any, Any]]] = (
            weakref.WeakKeyDictionary()
        )
        self._running: set[asyncio.Task[None]] = set()  # the loop holds tasks only weakly

    async def predict(self, model: LoadedModel, sequence: Sequence) -> Row:
        """This window's probabilities, computed in a batch with its concurrent neighbours.

        The window is featurized here, on the event loop (about 0.1 ms; a bad
        window fails its own request at once): the worker thread then only
        stacks arrays and waits on onnxruntime, which releases the GIL, instead
        of fighting the event loop for it.
        """
        graph = featurize_last_window(sequence, model.graph_spec)
        return await self.submit(model, "windows", graph, lambda gs: run_together(model, gs))

    async def predict_sequences(
        self, model: LoadedModel, sequences: SequenceOf[Sequence], batch: bool
    ) -> dict[str, np.ndarray]:
        """Head → [B, C], the answer after each sequence's last keyframe (``/predict``,
        ``/predict/batch``; all or nothing).

        A windowed model's single window joins the micro-batch; a stateful family's
        single sequence joins the sequences of concurrent requests, folded in one
        worker thread and read and run as one call (:func:`run_sequences`: eight
        whole demos in eight threads fought over the GIL and ran a third as fast); a
        batch request runs as one call (:meth:`LoadedModel.predict_sequences`).
        """
        if model.predictor.joins_window_batch and not batch:
            (sequence,) = sequences
            row = await self.predict(model, sequence)
            return {head: p[np.newaxis] for head, p in row.items()}
        if not batch:  # a stateful family's whole sequences: folded and read together
            (sequence,) = sequences
            return await self.submit(
                model, "sequences", sequence, lambda ss: run_sequences(model, ss)
            )
        return await self.call(lambda: model.predict_sequences(sequences, batch))

    async def infer(
        self, model: LoadedModel, feeds: dict[str, np.ndarray], names: list[str]
    ) -> dict[str, np.ndarray]:
        """v2 infer (REST and gRPC): output name → array for the graph tensors ``feeds``.

        A single window of a windowed model joins the ``/predict`` windows' queue, so
        concurrent v2 and ``/predict`` windows share one onnxruntime call (a v2 window
        at c = 8 was one call per request before: benchmarks/README.md); anything else
        (several graphs, a stateful family) is one call on the batch threads.
        """
        heads = {HEAD_OUTPUTS[head]: head for head in model.classes}
        single = model.predictor.joins_window_batch and not model.contract.state
        if single and feeds["graph_sizes"].shape[0] == 1 and set(names) <= set(heads):
            graph = GraphArrays(*(feeds[n] for n in GRAPH_INPUTS))
            row = await self.submit(model, "windows", graph, lambda gs: run_together(model, gs))
            return {n: row[heads[n]][np.newaxis] for n in names}
        arrays = await self.call(lambda: model.run(feeds, names))
        if not all(np.all(np.isfinite(a)) for a in arrays.values()):
            # Finite but extreme x (near the FP32 maximum) overflows inside the network.
            raise non_finite(model)
        return arrays

    def _count(self) -> None:
        if self.model_calls is not None:
            admitted = self.admitted() is not None
            self.model_calls.labels("true" if admitted else "false").inc()

    async def call(self, function: Callable[[], R]) -> R:
        """Run ``function`` on the batch threads (one-off calls: the encoder, v2 infer)."""
        self._count()
        if self._calls_waiting >= self.max_queue:
            raise self._shed("one-off calls")
        self._calls_waiting += 1
        try:
            return await asyncio.get_running_loop().run_in_executor(self._threads, function)
        finally:
            self._calls_waiting -= 1

    def _shed(self, what: str) -> Overloaded:
        return Overloaded(
            f"the batch queue of {what} is full: the limit GNET_MICRO_BATCH_QUEUE = "
            f"{self.max_queue} is reached; retry shortly",
            retry_after_s=1.0,
        )

    async def submit(self, model: LoadedModel, kind: str, item: T, run: Runner[T, R]) -> R:
        """``item``'s result, from ``run`` over the batch it joined (``kind`` names the queue)."""
        if not self.enabled:  # counted by call()
            (result,) = await self.call(lambda: run([item]))
            if isinstance(result, Exception):
                raise result
            return result
        self._count()
        queues = self._queues.setdefault(model, {})
        queue: _Queue[T, R] = queues.setdefault(kind, _Queue(run))
        if len(queue.waiting) >= self.max_queue:
            raise self._shed(kind)
        future: asyncio.Future[R] = asyncio.get_running_loop().create_future()
        queue.waiting.append((item, future))
        if not queue.running:
            if self.wait_s <= 0 or len(queue.waiting) >= self.max_batch:
                self._start(queue)
            elif queue.timer is None:
                loop = asyncio.get_running_loop()
                queue.timer = loop.call_later(self.wait_s, self._start, queue)
        with self.waiting():
            return await future

    def _start(self, queue: _Queue[T, R]) -> None:
        if queue.timer is not None:
            queue.timer.cancel()
            queue.timer = None
        if queue.running or not queue.waiting:
            return
        batch = queue.waiting[: self.max_batch]
        del queue.waiting[: self.max_batch]
        queue.running = True
        task = asyncio.get_running_loop().create_task(self._run(queue, batch))
        self._running.add(task)
        task.add_done_callback(self._running.discard)

    async def _run(self, queue: _Queue[T, R], batch: list[tuple[T, asyncio.Future[R]]]) -> None:
        rows: list[R | Exception]
        try:
            loop = asyncio.get_running_loop()
            items = [item for item, _ in batch]
            rows = await loop.run_in_executor(self._threads, queue.run, items)
        except Exception as error:  # the whole call failed: every caller hears of it
            rows = [error] * len(batch)
        finally:
            queue.running = False
        for (_, future), row in zip(batch, rows, strict=True):
            if future.done():  # the client went away
                continue
            if isinstance(row, Exception):
                future.set_exception(row)
            else:
                future.set_result(row)
        if queue.waiting:  # what queued while this batch ran goes out now
            self._start(queue)

    def close(self) -> None:
        self._threads.shutdown(wait=False, cancel_futures=True)
