"""Server-side micro-batching of concurrent ``/predict`` requests.

Under load, a single-window request spent two thirds of its time in the
model path (featurize, onnxruntime, the worker-thread handoff) and eight
requests in eight worker threads fought over the GIL
(``benchmarks/README.md``). So concurrent requests for one model version
are queued here and run together: each window is featurized as its request
arrives, the queued ones are stacked with ``batch_graphs`` and sent through
onnxruntime (``GNET_ORT_CHUNK`` windows a call) in a worker thread, and each
request gets its row back.

At most one batch per model version is in flight: while it runs, new
requests queue and go out as the next batch the moment it returns (up to
``GNET_MICRO_BATCH_MAX`` windows). With no batch in flight the first request waits
at most ``GNET_MICRO_BATCH_WAIT_MS`` for company (0: it goes at once, alone when
the service is idle), so the wait is bounded and an idle service adds none.
A window that fails featurization fails only its own request, before it queues.
"""

from __future__ import annotations

import asyncio
import weakref
from collections.abc import Sequence as SequenceOf
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from scene_graph import GraphArrays, Sequence, featurize_last_window
from service.errors import ApiError
from service.runtime import LoadedModel

Row = dict[str, np.ndarray]  # head → probabilities [C] of one window


def run_together(model: LoadedModel, graphs: SequenceOf[GraphArrays]) -> list[Row | Exception]:
    """The stacked windows through onnxruntime; a row (or an error) per window."""
    probabilities = model.predict_windows(graphs, check=False)
    finite = np.logical_and.reduce([np.isfinite(p).all(axis=1) for p in probabilities.values()])
    rows: list[Row | Exception] = []
    for i in range(len(graphs)):
        if finite[i]:
            rows.append({head: p[i] for head, p in probabilities.items()})
        else:
            message = f"{model.name}:{model.version} gave non-finite output"
            rows.append(ApiError(500, "internal_error", message))
    return rows


@dataclass(eq=False)
class _Queue:
    """The waiting requests of one model version, and whether a batch is out."""

    waiting: list[tuple[GraphArrays, asyncio.Future[Row]]] = field(default_factory=list)
    running: bool = False
    timer: asyncio.TimerHandle | None = None


class MicroBatcher:
    """One queue per loaded model version (dropped with the version on a reload)."""

    def __init__(self, max_batch: int, wait_s: float) -> None:
        self.max_batch = max_batch
        self.wait_s = wait_s
        # Its own threads and the loop's own executor call, not anyio's to_thread: a
        # round trip measured 21 µs against 105 µs under uvloop (benchmarks/README.md).
        self._threads = ThreadPoolExecutor(max_workers=4, thread_name_prefix="gnet-batch")
        self._queues: weakref.WeakKeyDictionary[LoadedModel, _Queue] = weakref.WeakKeyDictionary()
        self._running: set[asyncio.Task[None]] = set()  # the loop holds tasks only weakly

    async def predict(self, model: LoadedModel, sequence: Sequence) -> Row:
        """This window's probabilities, computed in a batch with its concurrent neighbours.

        The window is featurized here, on the event loop (about 0.1 ms; a bad
        window fails its own request at once): the worker thread then only
        stacks arrays and waits on onnxruntime, which releases the GIL, instead
        of fighting the event loop for it.
        """
        graph = featurize_last_window(sequence, model.spec)
        queue = self._queues.setdefault(model, _Queue())
        future: asyncio.Future[Row] = asyncio.get_running_loop().create_future()
        queue.waiting.append((graph, future))
        if not queue.running:
            if self.wait_s <= 0 or len(queue.waiting) >= self.max_batch:
                self._start(model, queue)
            elif queue.timer is None:
                loop = asyncio.get_running_loop()
                queue.timer = loop.call_later(self.wait_s, self._start, model, queue)
        return await future

    def _start(self, model: LoadedModel, queue: _Queue) -> None:
        if queue.timer is not None:
            queue.timer.cancel()
            queue.timer = None
        if queue.running or not queue.waiting:
            return
        batch = queue.waiting[: self.max_batch]
        del queue.waiting[: self.max_batch]
        queue.running = True
        task = asyncio.get_running_loop().create_task(self._run(model, queue, batch))
        self._running.add(task)
        task.add_done_callback(self._running.discard)

    async def _run(
        self,
        model: LoadedModel,
        queue: _Queue,
        batch: list[tuple[GraphArrays, asyncio.Future[Row]]],
    ) -> None:
        try:
            loop = asyncio.get_running_loop()
            graphs = [g for g, _ in batch]
            rows = await loop.run_in_executor(self._threads, run_together, model, graphs)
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
            self._start(model, queue)

    def close(self) -> None:
        self._threads.shutdown(wait=False, cancel_futures=True)
