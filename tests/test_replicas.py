"""Three ``gnet serve`` replicas behind Debian's haproxy over one S3 store (real processes).

SeaweedFS (the session's server) holds the store; each replica has its own
verified cache (``GNET_CACHE_DIR``); haproxy runs the shipped configuration
(``deploy/haproxy``). Under 16 concurrent clients sending a real MANIAC demo:
a promotion reaches every replica, a replica SIGKILLed is taken out with no
failed request, and with the object store stopped the replicas answer from
their caches, say so, and pick up a promotion once it is back.

A sequence begun on one replica resumes on another from its state token after
the first is SIGKILLed (the replicas share ``GNET_SEQUENCE_KEY``).

Heavy: about a minute of real processes (``make test`` runs it; ``-k 'not
replicas'`` skips it while iterating).
"""

from __future__ import annotations

import shutil
import subprocess
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from gnet_testing.haproxy import Haproxy
from gnet_testing.seaweedfs import BUCKET, SeaweedFS
from model_store import ModelStore, copy_version
from model_store._s3_objects import Objects, make_client
from model_store._s3_store import S3Store
from tests.routing import CLIENTS, KEY, Load, demo
from tests.service_fixtures import REPO, Server, gnet, trained_store

__all__ = ["demo", "trained_store"]  # the fixtures: a demo; MANIAC trained once a session


@dataclass
class Fleet:
    store: S3Store
    replicas: list[Server]
    haproxy: Haproxy
    folder: Path


@pytest.fixture(scope="module")
def fleet(
    trained_store: Path, seaweedfs: SeaweedFS, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Fleet]:
    folder = tmp_path_factory.mktemp("fleet")
    store = S3Store(Objects(make_client(), BUCKET, f"fleet-{uuid.uuid4().hex[:8]}/"))
    trained = ModelStore(trained_store)
    for _ in range(3):  # versions 1..3, the same files
        copy_version(trained, store, "maniac", trained.version_of("maniac", "production"))
    store.promote("maniac", 1)
    replicas: list[Server] = []
    haproxy: Haproxy | None = None
    try:
        for i in range(3):
            cache = str(folder / f"cache-{i}")
            replicas.append(
                Server(store.url, wait=False, models="maniac", cache_dir=cache, sequence_key=KEY)
            )
        for replica in replicas:
            replica.wait_ready(180)
        haproxy = Haproxy(folder, [r.url.removeprefix("http://") for r in replicas])
        haproxy.wait_routing()
        yield Fleet(store, replicas, haproxy, folder)
    finally:
        if haproxy is not None:
            haproxy.stop()
        for replica in replicas:
            if replica.proc.poll() is None:
                replica.stop()


def serving(server: Server) -> int | None:
    version: int | None = httpx.get(f"{server.url}/v1/models/maniac", timeout=30).json()["serving"]
    return version


def wait_serving(replicas: list[Server], version: int, since: float, timeout: float) -> list[float]:
    """Seconds from ``since`` until each replica served ``version``."""
    reached: dict[int, float] = {}
    while len(reached) < len(replicas):
        assert time.monotonic() - since < timeout, f"not every replica reached {version}: {reached}"
        for i, replica in enumerate(replicas):
            if i not in reached and serving(replica) == version:
                reached[i] = time.monotonic() - since
        time.sleep(0.02)
    return [reached[i] for i in range(len(replicas))]


def promote(store: S3Store, *args: str) -> float:
    """``gnet store promote|rollback …`` from a shell; the moment the alias was written."""
    done = subprocess.run(
        gnet("store", *args, "--store", store.url), cwd=REPO, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return time.monotonic()


def test_promotion_reaches_every_replica_with_no_failed_request(
    fleet: Fleet, demo: dict[str, Any]
) -> None:
    assert [serving(r) for r in fleet.replicas] == [1, 1, 1]
    with Load(fleet.haproxy.url, demo, pinned=True) as load:
        time.sleep(1.5)
        written = promote(fleet.store, "promote", "maniac", "2")
        delays = wait_serving(fleet.replicas, 2, written, timeout=60)
        time.sleep(1.0)
    print(
        f"\npromotion reached the replicas after {[round(d, 2) for d in delays]} s; "
        f"{load.count()} requests from {CLIENTS} clients"
    )
    assert load.failures() == [], load.errors
    for client in load.results:  # pinned to one replica each: the version never goes back
        versions = [v or 0 for _, v in client]  # no failures (checked above): all set
        assert versions == sorted(versions) and versions[-1] == 2, versions
    # How fast (the issue asks for 3 s) is a figure, not an assertion: tests carry no timing
    # thresholds here; benchmarks/replicas.py measures it on a quiet machine.
    assert len(delays) == len(fleet.replicas) == 3


def test_sigkill_of_a_replica_under_load_fails_no_request(
    fleet: Fleet, demo: dict[str, Any]
) -> None:
    victim = fleet.replicas[1]
    with Load(fleet.haproxy.url, demo, pinned=False) as load:
        time.sleep(1.5)
        before = load.count()
        victim.proc.kill()
        victim.proc.wait(timeout=10)
        down = fleet.haproxy.wait_for_line("gnet/gnet-2 is DOWN", 20)
        after_kill = load.count()
        time.sleep(1.5)
    print(f"\n{load.count()} requests, {load.count() - before} after the SIGKILL; haproxy: {down}")
    assert load.failures() == [], load.errors
    assert load.count() > after_kill > before  # it kept answering, on the other two


def test_object_store_down_replicas_answer_from_their_caches(
    fleet: Fleet, demo: dict[str, Any], seaweedfs: SeaweedFS
) -> None:
    live = [r for r in fleet.replicas if r.proc.poll() is None]
    newcomer: Server | None = None
    seaweedfs.stop()
    try:
        for replica in live:
            wait_store_state(replica, "unavailable", 60)
        with Load(fleet.haproxy.url, demo, pinned=False) as load:
            time.sleep(1.0)
        assert load.failures() == [] and load.count() > 0
        # a replica that starts now starts from a cache (a copy of replica 1's), and says so
        cache = fleet.folder / "cache-newcomer"
        shutil.copytree(fleet.folder / "cache-0", cache, ignore=shutil.ignore_patterns(".staging"))
        newcomer = Server(fleet.store.url, wait=False, models="maniac", cache_dir=str(cache))
        newcomer.wait_ready(180)
        ready = httpx.get(f"{newcomer.url}/readyz", timeout=30).json()
        assert ready["models"] == {"maniac": 2} and ready["store"].startswith("unavailable")
    finally:
        seaweedfs.restart()
    replicas = [*live, newcomer] if newcomer else live
    for replica in replicas:
        wait_store_state(replica, "ok", 60)
    written = promote(fleet.store, "promote", "maniac", "3")
    print(f"\nafter the store returned: promotion in {wait_serving(replicas, 3, written, 60)} s")
    if newcomer is not None:
        newcomer.stop()


def wait_store_state(replica: Server, state: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        ready = httpx.get(f"{replica.url}/readyz", timeout=30)
        if ready.status_code == 200 and ready.json()["store"].startswith(state):
            return
        assert time.monotonic() < deadline, f"readyz never said {state!r}: {ready.text}"
        time.sleep(0.1)


def test_a_sequence_resumes_on_another_replica_with_its_state_token(
    fleet: Fleet, demo: dict[str, Any]
) -> None:
    live = [i for i, r in enumerate(fleet.replicas) if r.proc.poll() is None]
    assert len(live) >= 2
    home, other = fleet.replicas[live[0]], fleet.replicas[live[1]]
    keyframes = demo["keyframes"]
    path = "/v1/models/maniac/sequences/resume-me"
    first = httpx.post(
        f"{home.url}{path}", json={"keyframes": keyframes[:4], "start": True}, timeout=60
    )
    assert first.status_code == 200, first.text
    home.proc.kill()  # the sequence's replica dies; its token lives on in the client
    home.proc.wait(timeout=10)
    fleet.haproxy.wait_for_line(f"gnet_sequences/gnet-{live[0] + 1} is DOWN", 20)
    body = {"keyframes": keyframes[4:8], "start": True, "state": first.json()["state"]}
    resumed = httpx.post(f"{fleet.haproxy.url}{path}", json=body, timeout=60)
    assert resumed.status_code == 200, resumed.text
    whole_body = {"keyframes": keyframes[:8], "start": True}
    whole = httpx.post(f"{other.url}/v1/models/maniac/sequences/whole", json=whole_body, timeout=60)
    assert whole.status_code == 200, whole.text
    assert resumed.json()["step"] == whole.json()["step"] == 8
    got, want = resumed.json()["recognition"], whole.json()["recognition"]
    assert got["label"] == want["label"]
    for label, p in want["probabilities"].items():
        assert abs(got["probabilities"][label] - p) < 1e-5
