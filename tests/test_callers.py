"""Callers, quotas and admission alone (service/dataplane/): who a request is from, the
keys file's checks, the per-caller rates and slots on an injected clock, the in-flight
bounds, the JSON nesting limit and the request cost limits."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest

from scene_graph import Keyframe
from service.dataplane.admission import Admission
from service.dataplane.callers import Callers
from service.dataplane.limits import CHAIN_KEYFRAME_WORK, RequestLimits
from service.dataplane.parsing import depth_of, parse_json
from service.failures import (
    InvalidInput,
    LimitExceeded,
    Overloaded,
    QuotaExceeded,
    Unauthenticated,
)
from service.settings import Settings

REPO_ROOT = Path(__file__).resolve().parents[1]
KEY = "robot-key-0123456789abcdefgh"


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _keys(tmp_path: Path, *clients: dict[str, object]) -> Path:
    path = tmp_path / "keys.json"
    path.write_text(json.dumps({"clients": list(clients)}))
    return path


def test_without_keys_the_caller_is_the_peer_address(tmp_path: Path) -> None:
    callers = Callers(Settings(store=tmp_path))
    assert callers.identify([], "10.0.0.7") == "peer:10.0.0.7"
    assert callers.identify(["anything"], "10.0.0.7") == "peer:10.0.0.7"  # keys are off
    assert callers.quotas("peer:10.0.0.7").max_sequences == 1000


def test_with_keys_every_caller_needs_a_valid_one(tmp_path: Path) -> None:
    path = _keys(tmp_path, {"client": "robot-7", "key": KEY, "max_sequences": 3})
    callers = Callers(Settings(store=tmp_path, api_keys_file=path))
    assert callers.identify([KEY], "10.0.0.7") == "key:robot-7"
    assert callers.quotas("key:robot-7").max_sequences == 3
    assert callers.quotas("key:robot-7").starts_per_s == 50  # the default, not overridden
    for sent, message in (
        ([], "required"),
        ([""], "required"),
        ([KEY + "x"], "invalid"),
        ([KEY, KEY], "sent 2 times"),  # one rule on every transport: never first or last
        ([KEY, "wrong-key-0123456789abcdefgh"], "sent 2 times"),
    ):
        with pytest.raises(Unauthenticated, match=message) as caught:
            callers.identify(sent, "10.0.0.7")
        assert caught.value.field == "x-api-key"


@pytest.mark.parametrize(
    ("clients", "message"),
    [
        ([{"client": "a", "key": "short"}], "at least 24"),
        ([{"client": "a b", "key": KEY}], "client"),
        ([{"client": "a", "key": KEY}, {"client": "b", "key": KEY}], "repeats"),
        ([{"client": "a", "key": KEY, "max_sequences": 0}], "max_sequences"),
        ([{"client": "a", "key": KEY, "colour": 1}], "colour"),
    ],
)
def test_a_bad_keys_file_is_refused_naming_the_problem(
    tmp_path: Path, clients: list[dict[str, object]], message: str
) -> None:
    path = _keys(tmp_path, *clients)
    with pytest.raises(ValueError, match=message):
        Callers(Settings(store=tmp_path, api_keys_file=path))
    with pytest.raises(ValueError, match="cannot read"):
        Callers(Settings(store=tmp_path, api_keys_file=tmp_path / "missing.json"))


def test_starts_per_second_per_caller(tmp_path: Path) -> None:
    clock = Clock()
    callers = Callers(Settings(store=tmp_path, caller_starts_per_s=5), clock=clock)
    for _ in range(5):  # a second's worth at once
        callers.note_start("peer:a")
    with pytest.raises(QuotaExceeded, match="GNET_CALLER_STARTS_PER_S = 5") as caught:
        callers.note_start("peer:a")
    assert caught.value.retry_after_s == pytest.approx(0.2)
    callers.note_start("peer:b")  # another caller is not slowed
    clock.now += 0.2
    callers.note_start("peer:a")


def test_bytes_per_second_per_caller_allow_one_largest_body(tmp_path: Path) -> None:
    clock = Clock()
    settings = Settings(
        store=tmp_path, caller_bytes_per_s=1000, max_body_bytes=4000, caller_max_wait_s=1
    )
    callers = Callers(settings, clock=clock)
    assert callers.bytes_wait("peer:a", 4000) == 0  # the burst is one largest body
    assert callers.bytes_wait("peer:a", 500) == pytest.approx(0.5)  # waits, not refused
    with pytest.raises(QuotaExceeded, match="GNET_CALLER_MAX_WAIT_S = 1") as caught:
        callers.bytes_wait("peer:a", 600)  # 1.1 s behind: past the wait bound
    assert caught.value.retry_after_s == pytest.approx(0.1)
    assert callers.bytes_wait("peer:b", 4000) == 0  # another caller is not slowed
    clock.now += 0.5
    assert callers.bytes_wait("peer:a", 500) == pytest.approx(0.5)  # the refused took nothing
    unlimited = Callers(Settings(store=tmp_path), clock=clock)  # the default: off
    for _ in range(100):
        assert unlimited.bytes_wait("peer:a", 4000) == 0


def test_a_chunked_body_is_bounded_by_its_wait_in_all(tmp_path: Path) -> None:
    """Each chunk's wait is small, but a body's chunks together wait at most the bound."""
    clock = Clock()
    settings = Settings(
        store=tmp_path, caller_bytes_per_s=1000, max_body_bytes=4000, caller_max_wait_s=1
    )
    callers = Callers(settings, clock=clock)
    callers.bytes_wait("peer:a", 4000)
    waited = 0.0
    for _ in range(2):
        wait = callers.bytes_wait("peer:a", 400, waited)
        assert wait == pytest.approx(0.4)
        clock.now += wait
        waited += wait
    with pytest.raises(QuotaExceeded, match=r"would wait 1\.2 s"):
        callers.bytes_wait("peer:a", 400, waited)


def test_websocket_slots_per_caller(tmp_path: Path) -> None:
    callers = Callers(Settings(store=tmp_path, caller_max_websockets=2))
    with callers.websocket("peer:a"), callers.websocket("peer:a"):
        refused = pytest.raises(QuotaExceeded, match="GNET_CALLER_MAX_WEBSOCKETS = 2")
        with refused, callers.websocket("peer:a"):
            pass
        with callers.websocket("peer:b"):
            pass
    with callers.websocket("peer:a"):  # given back on close
        pass


def test_admission_bounds_all_callers_and_each() -> None:
    async def scenario() -> None:
        admission = Admission(limit=3, per_caller=2)
        async with admission.admit("a"), admission.admit("a"):
            mine = pytest.raises(Overloaded, match="GNET_CALLER_MAX_INFLIGHT = 2")
            with mine as caught:
                async with admission.admit("a"):
                    pass
            assert caught.value.retry_after_s == 1.0
            everyone = pytest.raises(Overloaded, match="GNET_MAX_INFLIGHT = 3")
            async with admission.admit("b"):
                with everyone:
                    async with admission.admit("c"):
                        pass
        assert admission.inflight == admission.running == 0
        async with admission.admit("c"):
            pass

    asyncio.run(asyncio.wait_for(scenario(), 10))  # a broken queue fails, never hangs


def test_turns_go_fairly_by_cost_not_by_arrival() -> None:
    """One place: a heavy caller queues ten requests of 100 units, then a light caller
    five of 1 unit. The light ones all go next (after the one running), ahead of the heavy
    queue though they came last; the heavy ones keep their own order. In arrival order
    (FIFO) the light ones would go last; with every cost equal, the two would alternate."""

    async def scenario() -> list[str]:
        admission = Admission(limit=64, per_caller=32, running=1)
        order: list[str] = []
        gate = asyncio.Event()

        async def request(caller: str, cost: float, name: str) -> None:
            async with admission.admit(caller, cost):
                order.append(name)
                await gate.wait()

        tasks = [asyncio.create_task(request("heavy", 100, f"h{i}")) for i in range(10)]
        await asyncio.sleep(0)
        tasks += [asyncio.create_task(request("light", 1, f"l{i}")) for i in range(5)]
        await asyncio.sleep(0)
        assert admission.running == 1 and admission.waiting() == 14
        gate.set()
        await asyncio.gather(*tasks)
        assert admission.inflight == admission.running == admission.waiting() == 0
        return order

    order = asyncio.run(asyncio.wait_for(scenario(), 10))
    assert order[:6] == ["h0", "l0", "l1", "l2", "l3", "l4"], order
    assert order[6:] == [f"h{i}" for i in range(1, 10)]


def test_each_caller_waiting_gets_an_equal_share_of_the_turns_by_cost() -> None:
    """Two callers with 60 requests each queued, of 1 and of 2 units: over the first 30
    turns the cheap caller gets twice the turns of the dear one (20 and 10)."""

    async def scenario() -> list[str]:
        admission = Admission(limit=256, per_caller=128, running=1)
        order: list[str] = []

        async def request(caller: str, cost: float) -> None:
            async with admission.admit(caller, cost):
                order.append(caller)
                await asyncio.sleep(0)

        tasks = [asyncio.create_task(request(c, w)) for c, w in (("dear", 2), ("cheap", 1))]
        tasks += [asyncio.create_task(request("dear", 2)) for _ in range(59)]
        tasks += [asyncio.create_task(request("cheap", 1)) for _ in range(59)]
        await asyncio.gather(*tasks)
        return order

    first = asyncio.run(asyncio.wait_for(scenario(), 10))[:30]
    assert abs(first.count("cheap") - 20) <= 1 and abs(first.count("dear") - 10) <= 1, first


def test_a_request_that_leaves_while_waiting_hands_nothing_on_twice() -> None:
    async def scenario() -> None:
        admission = Admission(limit=8, per_caller=8, running=1)
        held = asyncio.Event()

        async def first() -> None:
            async with admission.admit("a"):
                await held.wait()

        async def waiter() -> None:
            async with admission.admit("b"):
                pass

        running = asyncio.create_task(first())
        await asyncio.sleep(0)
        waiting = asyncio.create_task(waiter())
        await asyncio.sleep(0)
        waiting.cancel()
        with pytest.raises(asyncio.CancelledError):
            await waiting
        assert admission.inflight == 1 and admission.waiting() == 0
        held.set()
        await running
        assert admission.inflight == admission.running == 0
        async with admission.admit("b"):  # the place is free again
            assert admission.running == 1

    asyncio.run(asyncio.wait_for(scenario(), 10))  # a broken queue fails, never hangs


def test_a_caller_over_its_byte_rate_waits_on_itself_up_to_the_bound(tmp_path: Path) -> None:
    clock = Clock()
    settings = Settings(
        store=tmp_path, caller_bytes_per_s=1000, max_body_bytes=4000, caller_max_wait_s=2
    )
    callers = Callers(settings, clock=clock)
    assert callers.bytes_wait("peer:a", 4000) == 0  # the burst: one largest body
    assert callers.bytes_wait("peer:a", 1500) == pytest.approx(1.5)  # waits, taken now
    with pytest.raises(QuotaExceeded, match="GNET_CALLER_MAX_WAIT_S = 2") as caught:
        callers.bytes_wait("peer:a", 1000)  # 2.5 s: over the bound, nothing taken
    assert caught.value.retry_after_s == pytest.approx(0.5)
    assert callers.bytes_wait("peer:b", 4000) == 0  # another caller is not slowed
    clock.now += 1.5
    assert callers.bytes_wait("peer:a", 1000) == pytest.approx(1.0)


def test_json_nesting_is_bounded_without_recursion() -> None:
    for text in ("[" * 200_000, "[" * 33 + "]" * 33, '{"a":' * 40 + "1" + "}" * 40):
        with pytest.raises(LimitExceeded, match="GNET_MAX_JSON_DEPTH = 32") as caught:
            parse_json(text, 32, "body")
        assert caught.value.field == "body"
    assert parse_json("[" * 32 + "]" * 32, 32, "body") is not None
    assert depth_of({"a": [[1], 2]}, 32) == 3
    with pytest.raises(InvalidInput, match="message is not valid JSON"):
        parse_json("{not", 32, "message")


def test_request_limits_name_the_setting_and_the_field(tmp_path: Path) -> None:
    limits = RequestLimits.of(
        Settings(store=tmp_path, max_edges=3, max_request_edges=5, max_request_work=12)
    )
    nodes = [{"id": i, "label": "Hand"} for i in range(3)]
    edge = {"source": 0, "target": 1, "relation": "touching"}
    small = Keyframe.model_validate({"nodes": nodes, "edges": [edge] * 2})
    limits.keyframes([small, small])  # 6 nodes + 4 edges + 2 keyframes: within all three
    raise_ = pytest.raises
    with raise_(LimitExceeded, match="GNET_MAX_EDGES = 3") as caught:
        limits.keyframes([small, Keyframe.model_validate({"nodes": nodes, "edges": [edge] * 4})])
    assert caught.value.field == "keyframes[1].edges"
    with raise_(LimitExceeded, match="GNET_MAX_REQUEST_EDGES = 5") as caught:
        limits.keyframes([small] * 3)
    assert caught.value.field == "keyframes"
    with raise_(LimitExceeded, match="GNET_MAX_REQUEST_WORK = 12") as caught:
        limits.batch([[small, small], [Keyframe.model_validate({"nodes": nodes})]])
    assert caught.value.field == "instances"
    # a keyframe costs work of its own, whatever its nodes: a chain step more (issue 27)
    empty = Keyframe.model_validate({})
    limits.keyframes([empty] * 12)
    with raise_(LimitExceeded, match="GNET_MAX_REQUEST_WORK = 12"):
        limits.keyframes([empty] * 13)
    with raise_(LimitExceeded, match="GNET_MAX_REQUEST_WORK = 12"):
        limits.keyframes([empty] * 2, per_keyframe=CHAIN_KEYFRAME_WORK)


def test_websocket_origins(tmp_path: Path) -> None:
    from service.routes.sequences import origin_allowed

    plain = Settings(store=tmp_path)
    assert origin_allowed(None, "127.0.0.1:8000", plain)  # not a browser
    assert origin_allowed("http://127.0.0.1:8000", "127.0.0.1:8000", plain)  # the demo page
    assert origin_allowed("http://gnet.example:8080", "gnet.example", plain)  # nginx's $host
    assert origin_allowed("http://[::1]:8000", "[::1]:8000", plain)
    assert not origin_allowed("http://evil.example", "127.0.0.1:8000", plain)
    assert not origin_allowed("null", "127.0.0.1:8000", plain)
    listed = Settings(store=tmp_path, ws_allowed_origins="https://app.example/, http://x.y")
    assert origin_allowed("https://app.example", "gnet.internal", listed)
    assert not origin_allowed("https://other.example", "gnet.internal", listed)
    assert origin_allowed(
        "https://other.example", "h", Settings(store=tmp_path, ws_allowed_origins="*")
    )


def test_an_example_api_key_is_refused_at_start(tmp_path: Path) -> None:
    example = json.loads((REPO_ROOT / "deploy" / "api-keys.json.example").read_text())
    path = _keys(tmp_path, *example["clients"])
    with pytest.raises(ValueError, match="example key"):
        Callers(Settings(store=tmp_path, api_keys_file=path))


def test_objects_are_counted_from_the_bytes_and_strings_do_not_count() -> None:
    from service.dataplane.scan import check_objects, objects_in

    body = b'{"keyframes": [{"nodes": [{"id": 1, "label": "{{{{\\"{{"}]}, {}]}'
    assert objects_in(body, bound=100) == body.count(b"{")  # under the bound: an upper bound
    assert objects_in(body, bound=2) == 4  # over it: exact, without the strings
    check_objects(body, bound=4, setting_limit=4)
    with pytest.raises(LimitExceeded, match="GNET_MAX_REQUEST_WORK = 3") as caught:
        check_objects(b'{"keyframes": [' + b"{}," * 9 + b"{}]}", bound=3, setting_limit=3)
    assert caught.value.field == "body"


def test_a_turn_is_lent_while_its_request_waits_on_the_model() -> None:
    """One place: A holds it while B waits for a turn; then A waits for its micro-batch
    (no CPU of its own) and lends its turn: B runs meanwhile, before A's answer comes; A
    takes a place back when it does, and every count is back to zero at the end. Without
    the lend B would wait for A, and the scenario fails on its timeout."""
    from service.dataplane.admission import turn_lent

    async def scenario() -> list[str]:
        admission = Admission(limit=8, per_caller=8, running=1)
        order: list[str] = []
        b_queued, answer = asyncio.Event(), asyncio.Event()

        async def a() -> None:
            async with admission.admit("a"):
                order.append("a runs")
                await b_queued.wait()
                with turn_lent():
                    await answer.wait()
                order.append(f"a answered, running {admission.running}")

        async def b() -> None:
            async with admission.admit("b"):
                order.append("b runs")
                answer.set()
                await asyncio.sleep(0)

        async def b_queued_first() -> None:
            task = asyncio.create_task(b())
            while admission.waiting() == 0:
                await asyncio.sleep(0)
            b_queued.set()  # B is queued before A lends: only the lend can let it in
            await task

        first = asyncio.create_task(a())
        await asyncio.sleep(0)
        await asyncio.gather(first, b_queued_first())
        assert admission.inflight == admission.running == admission.waiting() == 0
        return order

    order = asyncio.run(asyncio.wait_for(scenario(), 5))
    assert order[:2] == ["a runs", "b runs"], order
    assert order[2].startswith("a answered"), order
