"""The sequence engine: live sequences, one keyframe at a time, for every transport.

A table of live sequences keyed by (caller, model, sequence id): a caller's
sequences are its own namespace (:mod:`service.dataplane.callers`), so one
caller can neither see, step nor end another's, whatever the transport. Each
is pinned to the :class:`~service.runtime.LoadedModel` that started it
(moving ``production`` changes nothing for a running sequence; a new one
takes the new version) and carries its family's :class:`SequenceState` — the
last W − 1 keyframes of a windowed model, the state tensor of a temporal one
— which the model's predictor advances one keyframe at a time.

* Order: one sequence's steps take its lock (FIFO), so concurrent steps of
  one sequence apply in arrival order; steps of different sequences of one
  version meet in the micro-batcher and run as one onnxruntime call.
* All or nothing: a request's keyframes are applied to a copy of the state,
  committed only when every one succeeded and the result fits the limits
  below; a refused step leaves the sequence exactly as it was.
* Idle timeout (``GNET_SEQUENCE_IDLE_S``): a sequence untouched that long is
  expired, by :meth:`SequenceEngine.sweep` (a background task) or when next
  touched; the clock is injectable, so tests move time instead of sleeping.
* Caps, each refused and never met by evicting a live sequence: all live
  sequences (``GNET_MAX_SEQUENCES``), a caller's (``GNET_CALLER_MAX_SEQUENCES``
  or its key's quota), a caller's starts per second, the estimated bytes of
  one sequence (``GNET_MAX_SEQUENCE_BYTES``) and of all of them together
  (``GNET_SEQUENCE_MEMORY_MB``).
* Why not live: ended and expired ids are remembered (a bounded table), so a
  step for them says which, and an id never seen says "never started".
* Portable state: every answer carries an encrypted state token
  (:mod:`service.sequences.tokens`) bound to the model, the sequence id and
  the caller; a start with it resumes exactly there, on any replica sharing
  the key.

Nothing here imports a web framework: REST, WebSocket and gRPC call
:meth:`SequenceEngine.step` and map :mod:`service.failures` themselves.
"""

from __future__ import annotations

import asyncio
import time
import weakref
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext

import numpy as np

from scene_graph import GraphArrays, Keyframe
from service.batching import MicroBatcher, run_steps
from service.dataplane.callers import Callers
from service.failures import InvalidInput, InvalidStateToken, LimitExceeded, SequenceUnknown
from service.metrics import Metrics
from service.predictors import PreparedStep, SequenceState
from service.registry import ModelRegistry
from service.runtime import LoadedModel
from service.sequences.holdings import Holdings
from service.sequences.state_checks import check_state
from service.sequences.steps import StepAnswer, check_sequence_id, compact, ended, keyframe_error
from service.sequences.table import Key, SequenceTable
from service.sequences.tokens import StateTokens

LOCAL = "local"  # the caller of in-process use (tests, benchmarks)


class SequenceEngine:
    """Live sequences of one service process (see the module docstring)."""

    def __init__(
        self,
        registry: ModelRegistry,
        batcher: MicroBatcher,
        metrics: Metrics,
        *,
        tokens: StateTokens,
        callers: Callers,
        idle_s: float,
        max_sequences: int,
        max_keyframes: int,
        max_sequence_bytes: int,
        memory_bytes: int,
        clock: Callable[[], float] = time.monotonic,
        lend_turn: Callable[[], AbstractContextManager[None]] = nullcontext,
    ) -> None:
        self.registry = registry
        self.lend_turn = lend_turn  # while a step waits on its sequence's lock
        self.batcher = batcher
        self.metrics = metrics
        self.tokens = tokens
        # Each loaded version's initial state tensor: what its tokens carry the changes from.
        self._references: weakref.WeakKeyDictionary[LoadedModel, np.ndarray | None] = (
            weakref.WeakKeyDictionary()
        )
        self.callers = callers
        self.max_keyframes = max_keyframes
        holdings = Holdings(
            callers,
            max_sequences=max_sequences,
            max_sequence_bytes=max_sequence_bytes,
            memory_bytes=memory_bytes,
        )
        self.table = SequenceTable(metrics, holdings, idle_s, clock)

    def __len__(self) -> int:
        return len(self.table)

    def versions(self) -> set[tuple[str, int]]:
        """(model, version) of every live sequence: what a cache keeps for them."""
        return self.table.versions()

    @property
    def clock(self) -> Callable[[], float]:
        return self.table.clock

    @clock.setter
    def clock(self, clock: Callable[[], float]) -> None:  # tests move time
        self.table.clock = clock

    def sweep(self) -> int:
        """Expire every sequence idle for ``GNET_SEQUENCE_IDLE_S``; how many were."""
        return self.table.sweep()

    # -- starting ----------------------------------------------------------------

    async def _starting(
        self, key: Key, version: int | None, alias: str | None, token: str | None
    ) -> tuple[LoadedModel, SequenceState]:
        caller, name, sequence_id = key
        self.callers.note_start(caller)
        if token is None:
            model = await self.registry.get(name, version, alias)
            return model, model.predictor.initial_state()
        content = self.tokens.verify(token, name, sequence_id=sequence_id, caller=caller)
        model = await self.registry.get(name, content.version)
        family = model.predictor.family
        if content.family != family:
            raise InvalidStateToken(
                f"state token is of a {content.family} model; {name}:{model.version} is {family}",
                field="state",
            )
        kept = max(getattr(model.spec, "window", 1) - 1, 0)
        initial = model.predictor.initial_state()
        state = content.state_on(initial)
        check_state(state, initial, kept)
        return model, state

    # -- steps -------------------------------------------------------------------

    async def step(
        self,
        name: str,
        sequence_id: str,
        keyframes: Sequence[Keyframe],
        *,
        start: bool = False,
        end: bool = False,
        token: str | None = None,
        version: int | None = None,
        alias: str | None = None,
        window: GraphArrays | None = None,
        caller: str = LOCAL,
    ) -> StepAnswer:
        """Apply ``keyframes`` in order; the answer for the last one.

        ``start`` begins the sequence (again, if it is live), from ``token``'s
        state when one is given; without ``start`` the sequence must be live.
        ``end`` ends it after these keyframes. ``version``/``alias`` choose the
        version at a start (a resumed sequence keeps its token's version).
        ``window`` instead of keyframes: the newest window, already featurized
        (the v2 protocols send tensors); the state then carries no keyframes.
        ``caller`` names the namespace the sequence lives in.
        """
        key = (caller, name, check_sequence_id(sequence_id))
        if window is not None:
            if window.num_graphs != 1:
                raise InvalidInput(
                    f"a sequence step is one window: graph_sizes holds {window.num_graphs}",
                    code="invalid_tensor",
                    field="graph_sizes",
                )
        elif not keyframes:
            raise InvalidInput("a step needs at least one keyframe", field="keyframes")
        if len(keyframes) > self.max_keyframes:
            raise LimitExceeded(
                f"{len(keyframes)} keyframes exceed the limit GNET_MAX_KEYFRAMES = "
                f"{self.max_keyframes}",
                field="keyframes",
            )
        if token is not None and not start:
            raise InvalidInput("a state token resumes a sequence only with start", field="state")
        entry = self.table.lookup(key)
        created = False
        if start:
            model, state = await self._starting(key, version, alias, token)
            entry = self.table.lookup(key)  # the await may have let another request in
            if entry is None:
                entry, created = self.table.admit(key, model, state), True
        elif entry is None:
            raise self.table.unknown(key)
        async with entry.held(self.lend_turn):
            if entry.gone is not None:  # ended or expired while this step waited
                raise SequenceUnknown(name, sequence_id, entry.gone)
            if not start:
                model, state = entry.model, entry.state
            try:
                answer = await self._apply(model, state, key, keyframes, window)
                self.table.grow(key, entry, answer.state)
            except BaseException:
                if created:
                    self.table.drop_unstarted(key, entry)
                raise
            entry.model, entry.state = model, answer.state
            self.table.touched(key, entry)
            if end:
                self.table.forget(key, entry, "ended")
        return answer if not end else ended(answer)

    async def _apply(
        self,
        model: LoadedModel,
        state: SequenceState,
        key: Key,
        keyframes: Sequence[Keyframe],
        window: GraphArrays | None,
    ) -> StepAnswer:
        """``keyframes`` applied to ``state`` (a copy: the caller commits the result)."""
        predictor = model.predictor
        probabilities: dict[str, np.ndarray] = {}
        steps: Sequence[Keyframe | GraphArrays] = keyframes if window is None else [window]
        for i, step in enumerate(steps):
            try:
                if isinstance(step, GraphArrays):
                    prepared = PreparedStep(graph=step, window=(), before=state)
                else:
                    prepared = predictor.prepare(state, step)
            except Exception as error:
                raise keyframe_error(error, i) from error
            result = await self.batcher.submit(
                model, "steps", prepared, lambda steps: run_steps(model, predictor, steps)
            )
            probabilities, state = result.probabilities, result.state
        state = compact(state, model.spec)
        caller, _, sequence_id = key
        token = self.tokens.sign(
            model.name,
            model.version,
            predictor.family,
            state,
            sequence_id=sequence_id,
            caller=caller,
            reference=self._reference(model),
        )
        return StepAnswer(model, sequence_id, state.steps, probabilities, state, token, False)

    def _reference(self, model: LoadedModel) -> np.ndarray | None:
        if model not in self._references:
            self._references[model] = model.predictor.initial_state().tensor
        return self._references[model]

    def pinned(self, name: str, sequence_id: str, caller: str = LOCAL) -> LoadedModel | None:
        """The version a live sequence runs on (None: not live): a step's tensors are
        decoded against it, not against whatever the default is now."""
        entry = self.table.lookup((caller, name, check_sequence_id(sequence_id)))
        return None if entry is None or entry.gone is not None else entry.model

    def token_sequence(self, name: str, token: str, caller: str = LOCAL) -> str:
        """The sequence id a valid token of ``caller`` belongs to (the WebSocket adopts it)."""
        return self.tokens.verify(token, name, sequence_id=None, caller=caller).sequence_id

    async def resume(
        self, name: str, sequence_id: str, token: str, caller: str = LOCAL
    ) -> StepAnswer:
        """Start (or restart) a sequence from ``token``'s state, without a keyframe."""
        key = (caller, name, check_sequence_id(sequence_id))
        model, state = await self._starting(key, None, None, token)
        entry = self.table.lookup(key)
        if entry is None:
            self.table.admit(key, model, state)
        else:
            async with entry.held(self.lend_turn):
                self.table.grow(key, entry, state)
                entry.model, entry.state = model, state
                self.table.touched(key, entry)
        return StepAnswer(model, sequence_id, state.steps, {}, state, token, False)

    async def end(
        self, name: str, sequence_id: str, caller: str = LOCAL
    ) -> tuple[LoadedModel, int]:
        """End a live sequence; its version and the keyframes it read."""
        key = (caller, name, check_sequence_id(sequence_id))
        entry = self.table.lookup(key)
        if entry is None:
            raise self.table.unknown(key)
        async with entry.held(self.lend_turn):
            if entry.gone is not None:
                raise SequenceUnknown(name, sequence_id, entry.gone)
            self.table.forget(key, entry, "ended")
            return entry.model, entry.state.steps

    async def sweep_forever(self, interval_s: float) -> None:
        while True:
            await asyncio.sleep(interval_s)
            self.sweep()
