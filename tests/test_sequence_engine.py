"""The sequence engine alone (no transport): idle timeout and cap on an injected clock,
arrival order, all-or-nothing steps, 2,000 live sequences and their memory."""

from __future__ import annotations

import asyncio
import gc
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from scene_graph import Keyframe
from service.assembly import Service
from service.failures import InvalidStateToken, SequenceUnknown, TooManySequences
from service.sequences.engine import SequenceEngine
from service.settings import Settings
from tests.service_fixtures import trained_store

__all__ = ["trained_store"]


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def keyframes(data_root: Path) -> list[Keyframe]:
    from training.data.maniac import load_maniac

    return list(load_maniac(data_root)["test"][0].sequence.keyframes)


def run(trained_store: Path, body: Any, **settings: Any) -> Any:
    """``body(engine, clock)`` against a started service over the trained store."""

    async def main() -> Any:
        service = Service(Settings(store=trained_store, reload_interval_s=0.05, **settings))
        clock = Clock()
        service.sequences.clock = clock
        await service.start()
        try:
            for _ in range(400):
                if service.registry.ready:
                    break
                await asyncio.sleep(0.025)
            return await body(service.sequences, clock)
        finally:
            await service.stop()

    return asyncio.run(main())


def test_idle_sequences_expire_and_say_so(trained_store: Path, keyframes: list[Keyframe]) -> None:
    async def body(engine: SequenceEngine, clock: Clock) -> None:
        await engine.step("maniac", "a", keyframes[:1], start=True)
        await engine.step("maniac", "b", keyframes[:1], start=True)
        clock.now += 59
        await engine.step("maniac", "b", keyframes[1:2])  # b was touched: 60 s from now
        clock.now += 1
        assert engine.sweep() == 1 and len(engine) == 1
        with pytest.raises(SequenceUnknown) as caught:
            await engine.step("maniac", "a", keyframes[1:2])
        assert caught.value.reason == "expired" and "expired" in caught.value.message
        answer = await engine.step("maniac", "b", keyframes[2:3])
        assert answer.step == 3
        clock.now += 60  # no sweep: the next touch finds it expired all the same
        with pytest.raises(SequenceUnknown, match="expired"):
            await engine.step("maniac", "b", keyframes[3:4])
        with pytest.raises(SequenceUnknown, match="never started"):
            await engine.step("maniac", "c", keyframes[:1])
        text = engine.metrics.exposition().decode()
        assert 'gnet_sequences_expired_total{model="maniac"} 2.0' in text
        assert 'gnet_sequences_live{model="maniac"} 0.0' in text

    run(trained_store, body, sequence_idle_s=60)


def test_the_cap_refuses_and_never_evicts(trained_store: Path, keyframes: list[Keyframe]) -> None:
    async def body(engine: SequenceEngine, clock: Clock) -> None:
        for i in range(3):
            await engine.step("maniac", f"s{i}", keyframes[:1], start=True)
        with pytest.raises(TooManySequences) as caught:
            await engine.step("maniac", "s3", keyframes[:1], start=True)
        assert caught.value.retry_after_s is not None and "GNET_MAX_SEQUENCES" in str(caught.value)
        for i in range(3):  # none was evicted
            assert (await engine.step("maniac", f"s{i}", keyframes[1:2])).step == 2
        clock.now += 10  # all idle now: a start makes room by expiring them, not evicting
        assert (await engine.step("maniac", "s3", keyframes[:1], start=True)).step == 1
        assert len(engine) == 1
        text = engine.metrics.exposition().decode()
        assert 'gnet_sequences_refused_total{model="maniac"} 1.0' in text

    run(trained_store, body, sequence_idle_s=10, max_sequences=3)


def test_steps_of_one_sequence_apply_in_arrival_order(
    trained_store: Path, keyframes: list[Keyframe]
) -> None:
    async def body(engine: SequenceEngine, clock: Clock) -> None:
        await engine.step("maniac", "o", keyframes[:1], start=True)
        answers = await asyncio.gather(
            *(engine.step("maniac", "o", [k]) for k in keyframes[1:21]),
            *(engine.step("maniac", f"other{i}", keyframes[:1], start=True) for i in range(20)),
        )
        assert [a.step for a in answers[:20]] == list(range(2, 22))
        # The 20th step's window is keyframes 17..20: the state was advanced in order.
        assert [len(k.nodes) for k in answers[19].state.keyframes] == [
            len(k.nodes) for k in keyframes[18:21]
        ]

    run(trained_store, body, micro_batch_wait_ms=2, caller_starts_per_s=1000)


def test_a_bad_keyframe_changes_nothing(trained_store: Path, keyframes: list[Keyframe]) -> None:
    dog = Keyframe.model_validate({"nodes": [{"id": 1, "label": "Dog"}]})

    async def body(engine: SequenceEngine, clock: Clock) -> None:
        first = await engine.step("maniac", "x", keyframes[:2], start=True)
        with pytest.raises(ValueError, match="Dog") as caught:
            await engine.step("maniac", "x", [keyframes[2], dog])
        assert getattr(caught.value, "field", "").startswith("keyframes[1].nodes[0]")
        again = await engine.step("maniac", "x", keyframes[2:3])
        assert again.step == 3  # the failed request's keyframe 2 was not kept
        with pytest.raises(ValueError, match="Dog"):
            await engine.step("maniac", "fresh", [dog], start=True)
        with pytest.raises(SequenceUnknown, match="never started"):
            await engine.step("maniac", "fresh", keyframes[:1])
        with pytest.raises(InvalidStateToken, match="does not verify"):
            await engine.step("maniac", "y", keyframes[:1], start=True, token=first.token[:-3])
        with pytest.raises(InvalidStateToken, match="model 'maniac', not 'msrc9'"):
            await engine.step("msrc9", "y", keyframes[:1], start=True, token=first.token)

    run(trained_store, body)


def test_two_thousand_live_sequences(trained_store: Path, keyframes: list[Keyframe]) -> None:
    """2,000 sequences live at once, each with a full window of context; their
    memory is reported (``-s``), not asserted."""

    async def body(engine: SequenceEngine, clock: Clock) -> None:
        await engine.step("maniac", "warm", keyframes[:4], start=True)
        sent = [k.model_dump_json() for k in keyframes[:11]]
        tracemalloc.start()
        before = tracemalloc.take_snapshot()
        answers = await asyncio.gather(
            *(  # each sequence's keyframes parsed anew, as from its own client
                engine.step(
                    "maniac",
                    f"live{i}",
                    [Keyframe.model_validate_json(j) for j in sent[i % 8 : i % 8 + 4]],
                    start=True,
                )
                for i in range(2000)
            )
        )
        steps = [a.step for a in answers]
        del answers  # what stays is what the table holds
        gc.collect()
        after = tracemalloc.take_snapshot()
        tracemalloc.stop()
        grown = sum(s.size_diff for s in after.compare_to(before, "filename"))
        assert len(engine) == 2001 and steps == [4] * 2000
        print(
            f"\nmemory per idle sequence: {grown / 2000:.0f} bytes "
            "(2,000 live MANIAC sequences, W - 1 = 3 keyframes each, tracemalloc)"
        )
        again = await asyncio.gather(
            *(engine.step("maniac", f"live{i}", keyframes[9:10]) for i in range(2000))
        )
        assert all(a.step == 5 for a in again) and len(engine) == 2001
        same = [a for i, a in enumerate(again) if i % 8 == 0]
        for a in same[1:]:  # equal histories give equal answers
            for head, p in a.probabilities.items():
                np.testing.assert_allclose(p, same[0].probabilities[head], atol=1e-6, rtol=0)

    # 2,000 starts at once from one caller: its quotas raised to let them in.
    run(
        trained_store,
        body,
        micro_batch_wait_ms=1,
        caller_max_sequences=5000,
        caller_starts_per_s=5000,
        caller_sequence_memory_mb=1024,
        micro_batch_queue=4096,
    )
