"""The request path's defects of issue 35, each reproduced: the fair queue's tags, a
cancelled request's cost, a compressed body's cost, waits on the byte rate, a queued
request whose client has gone, steps queued on one sequence, and a server-side validation
failure. The ASGI app is driven by hand (scope, receive, send) where a test needs to say
when the client leaves."""

from __future__ import annotations

import asyncio
import gzip
import json
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import BaseModel

from scene_graph import Keyframe
from service.assembly import Service
from service.dataplane.admission import Admission
from service.settings import Settings
from tests.service_fixtures import in_process_client, trained_store

__all__ = ["trained_store"]
TIMEOUT_S = 10.0  # every wait on a turn is bounded: a broken queue fails, never hangs


def bounded(scenario: Callable[[], Awaitable[Any]]) -> Any:
    return asyncio.run(asyncio.wait_for(scenario(), TIMEOUT_S))


# -- 1: the fair queue's tags are bounded -------------------------------------------------


def test_one_off_callers_leave_no_tags_behind() -> None:
    """5,000 callers of one request each, uncontended, then under a steady caller's load:
    no tag is left once they are idle and the virtual time has passed them."""

    async def scenario() -> int:
        admission = Admission(limit=64, per_caller=16, running=1)
        for i in range(5000):
            async with admission.admit(f"peer:10.0.{i // 250}.{i % 250}", 3.0):
                pass
        assert len(admission.tags) == 0
        most = 0

        async def steady() -> None:
            for _ in range(600):
                async with admission.admit("steady", 1.0):
                    await asyncio.sleep(0)

        async def one_off(i: int) -> None:
            nonlocal most
            async with admission.admit(f"once:{i}", 1.0):
                most = max(most, len(admission.tags))
                await asyncio.sleep(0)

        load = asyncio.create_task(steady())
        for i in range(500):
            await one_off(i)
            most = max(most, len(admission.tags))
        await load
        return most

    most = bounded(scenario)
    assert most <= 4, most  # the steady caller, the one-off running, one or two passed


def test_idle_tags_above_the_virtual_time_are_capped() -> None:
    from service.dataplane.fair_tags import FairTags

    tags = FairTags(max_idle=10)
    for i in range(100):
        tags.arrive(f"c{i}", 1000.0)  # V never moves: every tag stays above it
        tags.idle(f"c{i}")
    assert len(tags) == 10
    tags.busy_period_ended()
    assert len(tags) == 0 and tags.virtual >= 1000.0


# -- 2: a request cancelled while queued gives its cost back ------------------------------


def test_a_cancelled_request_gives_its_cost_back() -> None:
    """16 requests of 1 MiB from a, cancelled while queued, must not push a's next
    1-unit request behind 200 of b's: it goes first."""

    async def scenario() -> list[str]:
        admission = Admission(limit=512, per_caller=256, running=1)
        order: list[str] = []
        release = asyncio.Event()

        async def blocker() -> None:
            async with admission.admit("blocker"):
                await release.wait()

        async def request(caller: str, cost: float, name: str) -> None:
            async with admission.admit(caller, cost):
                order.append(name)

        held = asyncio.create_task(blocker())
        await asyncio.sleep(0)
        heavy = [asyncio.create_task(request("a", 1025, f"heavy{i}")) for i in range(16)]
        await asyncio.sleep(0)
        for task in heavy:
            task.cancel()
        await asyncio.gather(*heavy, return_exceptions=True)
        light = [asyncio.create_task(request("b", 1, f"b{i}")) for i in range(200)]
        await asyncio.sleep(0)
        mine = asyncio.create_task(request("a", 1, "a"))
        await asyncio.sleep(0)
        release.set()
        await asyncio.gather(held, mine, *light)
        return order

    order = bounded(scenario)
    assert order.index("a") <= 1, order[:5]


# -- 3, 4, 5: the HTTP entry, driven by hand ----------------------------------------------


class Client:
    """One HTTP request to the app: its body in one message, then (once ``leave`` is set)
    gone; with ``leave`` set from the start, gone before its body."""

    def __init__(self, path: str, body: bytes, headers: dict[str, str] | None = None) -> None:
        sent = {"content-length": str(len(body)), "content-type": "application/json"}
        sent.update(headers or {})
        self.scope = {
            "type": "http",
            "asgi": {"version": "3.0"},
            "http_version": "1.1",
            "method": "POST",
            "scheme": "http",
            "path": path,
            "raw_path": path.encode(),
            "query_string": b"",
            "headers": [(k.encode(), v.encode()) for k, v in sent.items()],
            "client": ("127.0.0.9", 40000),
            "server": ("127.0.0.1", 8000),
        }
        self.body = body
        self.leave = asyncio.Event()
        self.status: int | None = None
        self._sent_body = False

    async def receive(self) -> dict[str, Any]:
        if self.leave.is_set() and not self._sent_body:  # it left before sending its body
            return {"type": "http.disconnect"}
        if not self._sent_body:
            self._sent_body = True
            return {"type": "http.request", "body": self.body, "more_body": False}
        await self.leave.wait()
        return {"type": "http.disconnect"}

    async def send(self, message: dict[str, Any]) -> None:
        if message["type"] == "http.response.start":
            self.status = message["status"]


@asynccontextmanager
async def started(settings: Settings) -> AsyncIterator[tuple[Any, Service]]:
    from service.app import create_app

    app = create_app(settings)
    async with app.router.lifespan_context(app):
        yield app, app.state.gnet


def statuses(service: Service) -> dict[str, float]:
    counted: dict[str, float] = {}
    for family in service.metrics.requests.collect():
        for sample in family.samples:
            if sample.name.endswith("_total"):
                status = sample.labels["status"]
                counted[status] = counted.get(status, 0.0) + sample.value
    return counted


def test_byte_rate_waits_hold_the_callers_places_and_a_gone_client_is_a_499(
    tmp_path: Path,
) -> None:
    """A caller in debt opens eight zero-length requests: only its three places wait, the
    rest are refused at once (503); one whose client leaves during the wait is a 499."""
    settings = Settings(
        store=tmp_path,
        caller_bytes_per_s=10_000,
        max_body_bytes=20_000,
        caller_max_wait_s=2,
        caller_max_inflight=3,
    )

    async def scenario() -> tuple[list[int | None], dict[str, float]]:
        async with started(settings) as (app, service):
            path = "/v1/models/maniac/predict"
            for size in (20_000, 10_000):  # the burst, then 1 s into debt
                service.callers.bytes_wait("peer:127.0.0.9", size)
            clients = [Client(path, b"") for _ in range(8)]
            clients[0].leave.set()  # gone before its wait ends
            await asyncio.gather(*(app(c.scope, c.receive, c.send) for c in clients))
            return [c.status for c in clients], statuses(service)

    answered, counted = bounded(scenario)
    assert answered[0] is None, answered  # nobody to answer
    assert answered.count(503) == 5, answered
    assert counted.get("499") == 1 and "500" not in counted, counted


def test_a_queued_request_whose_client_has_gone_leaves_the_queue(tmp_path: Path) -> None:
    """The one turn is held; a request queued behind it loses its client: it leaves the
    queue at once (not when the turn would come), never runs, and is logged as 499."""
    settings = Settings(store=tmp_path, running_requests=1)

    async def scenario() -> tuple[int | None, dict[str, float], int]:
        async with started(settings) as (app, service):
            admission = service.admission
            release = asyncio.Event()

            async def blocker() -> None:
                async with admission.admit("blocker"):
                    await release.wait()

            held = asyncio.create_task(blocker())
            await asyncio.sleep(0)
            client = Client("/v1/models/maniac/predict", b'{"keyframes": [{}]}')
            request = asyncio.create_task(app(client.scope, client.receive, client.send))
            while admission.waiting() == 0:
                await asyncio.sleep(0.01)
            client.leave.set()
            await request  # while the blocker still holds the turn
            left_waiting = admission.waiting()
            release.set()
            await held
            return client.status, statuses(service), left_waiting

    status, counted, left_waiting = bounded(scenario)
    assert status is None and left_waiting == 0
    assert counted.get("499") == 1 and "404" not in counted, counted  # it never ran


def test_a_compressed_body_costs_its_inflated_size(tmp_path: Path) -> None:
    """gzip of 600 KB that packs to a few KB: charged 600 KB of byte rate (the second one
    would wait 2 s, past the bound: 429) and ~600 units of turn, not its packed size."""
    settings = Settings(
        store=tmp_path, caller_bytes_per_s=100_000, max_body_bytes=1 << 20, caller_max_wait_s=1
    )
    plain = json.dumps({"inputs": [], "pad": " " * 600_000}).encode()
    packed = gzip.compress(plain)
    assert len(packed) < 5_000

    async def scenario() -> tuple[list[int | None], list[float]]:
        async with started(settings) as (app, service):
            costs: list[float] = []
            turn = service.admission.turn

            def spy(caller: str, cost: float = 1.0, gone: Any = None) -> Any:
                costs.append(cost)
                return turn(caller, cost, gone)

            service.admission.turn = spy  # type: ignore[method-assign]
            answered = []
            for _ in range(2):
                client = Client("/v2/models/maniac/infer", packed, {"content-encoding": "gzip"})
                await app(client.scope, client.receive, client.send)
                answered.append(client.status)
            return answered, costs

    answered, costs = bounded(scenario)
    assert answered == [404, 429], answered  # no such model, then over the byte rate
    assert costs and costs[0] >= len(plain) / 1024, costs


def test_a_compressed_v1_body_is_answered_as_the_plain_one(
    trained_store: Path, data_root: Path
) -> None:
    from training.data.maniac import load_maniac

    frames = load_maniac(data_root)["test"][0].sequence.model_dump(mode="json")["keyframes"]
    body = json.dumps({"keyframes": frames[:4]}).encode()

    async def scenario() -> tuple[httpx.Response, httpx.Response]:
        async with in_process_client(Settings(store=trained_store, models="maniac")) as client:
            path = "/v1/models/maniac/predict"
            plain = await client.post(path, content=body)
            packed = await client.post(
                path, content=gzip.compress(body), headers={"content-encoding": "gzip"}
            )
            return plain, packed

    plain, packed = bounded(scenario)
    assert plain.status_code == packed.status_code == 200, packed.text
    assert plain.json()["recognition"] == packed.json()["recognition"]


# -- 6: steps queued on one sequence lend their turns --------------------------------------


def test_steps_waiting_on_their_sequence_lend_their_turns(
    trained_store: Path, data_root: Path
) -> None:
    """Two turns; an earlier step holds sequence s's lock; three more steps of s take
    turns and wait on the lock. Another caller's request must get a turn meanwhile."""
    from training.data.maniac import load_maniac

    keyframes = list(load_maniac(data_root)["test"][0].sequence.keyframes)[:4]

    async def scenario() -> list[str]:
        service = Service(Settings(store=trained_store, models="maniac", running_requests=2))
        await service.start()
        try:
            while not service.registry.ready:
                await asyncio.sleep(0.02)
            engine, admission = service.sequences, service.admission
            await engine.step("maniac", "s", keyframes[:1], start=True, caller="robot")
            entry = engine.table.lookup(("robot", "maniac", "s"))
            assert entry is not None
            order: list[str] = []

            async def step(frame: Keyframe) -> None:
                async with admission.admit("robot"):
                    await engine.step("maniac", "s", [frame], caller="robot")
                order.append("step")

            async def other() -> None:
                async with admission.admit("other"):
                    order.append("other")

            await entry.lock.acquire()  # a long step of s in progress
            steps = [asyncio.create_task(step(k)) for k in keyframes[1:4]]
            while admission.waiting() or admission.inflight < 3:
                await asyncio.sleep(0.01)
            await asyncio.wait_for(other(), 2.0)  # fails if the steps hold both turns
            entry.lock.release()
            await asyncio.gather(*steps)
            return order
        finally:
            await service.stop()

    order = bounded(scenario)
    assert order == ["other", "step", "step", "step"], order


# -- 9: a server-side validation failure is the server's: 500, logged, on both paths ------


class _Strict(BaseModel):
    n: int


def test_a_server_side_validation_failure_is_a_500_on_both_paths(
    trained_store: Path, data_root: Path, monkeypatch: pytest.MonkeyPatch, caplog: Any
) -> None:
    from service.dataplane.entry import DataPlane
    from training.data.maniac import load_maniac

    async def broken(self: DataPlane, model: Any, body: Any) -> Any:
        return _Strict.model_validate({"n": "not a number"})  # the server's own data

    monkeypatch.setattr(DataPlane, "predict", broken)
    frames = load_maniac(data_root)["test"][0].sequence.model_dump(mode="json")["keyframes"]

    async def scenario() -> list[httpx.Response]:
        async with in_process_client(Settings(store=trained_store, models="maniac")) as client:
            path = "/v1/models/maniac/predict"
            return [  # the direct path, then FastAPI's route (an unknown query parameter)
                await client.post(path, json={"keyframes": frames[:2]}),
                await client.post(f"{path}?unknown=1", json={"keyframes": frames[:2]}),
            ]

    with caplog.at_level("ERROR"):
        answers = bounded(scenario)
    assert [a.status_code for a in answers] == [500, 500], [a.text for a in answers]
    assert all(a.json()["detail"]["code"] == "internal_error" for a in answers)
    logged = [r for r in caplog.records if r.getMessage() == "unhandled error"]
    assert len(logged) == 2, [r.getMessage() for r in caplog.records]


# -- the cap of running requests is the setting's ------------------------------------------


def test_the_cap_of_running_requests_is_passed_in(tmp_path: Path) -> None:
    service = Service(Settings(store=tmp_path, running_requests=3, max_inflight=40))
    assert service.admission.running_limit == 3 and service.admission.limit == 40
