"""Debian's nginx running ``deploy/nginx/gnet.conf`` in front of three ``gnet serve`` replicas.

The configuration is the shipped one, rendered for 127.0.0.1 ports and
checked by ``nginx -t``; the compose file's copy must be the same render for
``gnet-1..3``. Then the routing test haproxy gets (``test_replicas.py``):
health through the proxy, sequences pinned to one replica by their id, and a
replica SIGKILLed under 16 clients without one failed request. nginx (open
source) has no active health checks: the killed replica is found by the
refused connections and each request that met one is passed to the next
replica, which its error log shows.

The replicas serve a folder store (routing is what is tested here; the S3
store behind replicas is ``test_replicas.py``'s).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from gnet_testing.deploy import REPO, renderer
from gnet_testing.nginx import Nginx, check, write_config
from tests.routing import KEY, Load, demo
from tests.service_fixtures import Server, trained_store

__all__ = ["demo", "trained_store"]


def test_the_shipped_configuration_passes_nginx_t(tmp_path: Path) -> None:
    render = renderer("nginx").render
    compose = render("8080", ["gnet-1:8000", "gnet-2:8000", "gnet-3:8000"])
    assert (REPO / "deploy" / "nginx" / "gnet.conf").read_text() == compose
    checked = check(
        write_config(tmp_path / "ok", "127.0.0.1:18080", ["127.0.0.1:1", "127.0.0.1:2"])
    )
    assert checked.returncode == 0, checked.stderr
    assert "test is successful" in checked.stderr
    for text in ("hash $gnet_v2_sequence consistent", "least_conn", "non_idempotent"):
        assert text in compose
    broken = write_config(tmp_path / "broken", "127.0.0.1:18080", ["127.0.0.1:1"])
    (broken.parent / "gnet.conf").write_text(compose.replace("least_conn;", "least_busy;"))
    refused = check(broken)
    assert refused.returncode != 0 and "least_busy" in refused.stderr, refused.stderr


@dataclass
class Fleet:
    replicas: list[Server]
    nginx: Nginx


@pytest.fixture(scope="module")
def fleet(trained_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    folder = tmp_path_factory.mktemp("nginx-fleet")
    replicas: list[Server] = []
    nginx: Nginx | None = None
    try:
        for _ in range(3):
            replicas.append(Server(trained_store, wait=False, models="maniac", sequence_key=KEY))
        for replica in replicas:
            replica.wait_ready(180)
        nginx = Nginx(folder / "nginx", [r.url.removeprefix("http://") for r in replicas])
        nginx.wait_routing()
        yield Fleet(replicas, nginx)
    finally:
        if nginx is not None:
            nginx.stop()
        for replica in replicas:
            if replica.proc.poll() is None:
                replica.stop()


def test_health_through_nginx(fleet: Fleet) -> None:
    for path in ("/v2/health/ready", "/readyz", "/healthz"):
        response = httpx.get(f"{fleet.nginx.url}{path}", timeout=30)
        assert response.status_code == 200, (path, response.text)
    assert httpx.get(f"{fleet.nginx.url}/readyz", timeout=30).json()["models"] == {"maniac": 1}


def holders(fleet: Fleet, sequence: str, keyframe: dict[str, Any]) -> list[int]:
    """Which replicas hold the live sequence (a step without ``start`` succeeds only there)."""
    found = []
    for i, replica in enumerate(fleet.replicas):
        url = f"{replica.url}/v1/models/maniac/sequences/{sequence}"
        if httpx.post(url, json={"keyframes": [keyframe]}, timeout=60).status_code == 200:
            found.append(i)
    return found


def test_a_sequence_sticks_to_one_replica(fleet: Fleet, demo: dict[str, Any]) -> None:
    keyframes = demo["keyframes"]
    homes = []
    for n in range(12):
        sequence = f"pinned-{n}"
        url = f"{fleet.nginx.url}/v1/models/maniac/sequences/{sequence}"
        first = httpx.post(url, json={"keyframes": keyframes[:2], "start": True}, timeout=60)
        assert first.status_code == 200, first.text
        for step in range(2, 6):  # no state token: only the replica that holds it can answer
            answer = httpx.post(url, json={"keyframes": [keyframes[step]]}, timeout=60)
            assert answer.status_code == 200, answer.text
            assert answer.json()["step"] == step + 1
        (home,) = holders(fleet, sequence, keyframes[6])  # exactly one replica has it
        homes.append(home)
    assert len(set(homes)) > 1, homes  # hashed over the replicas, not all sent to one


def wait_count(load: Load, count: int, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while load.count() < count:
        assert time.monotonic() < deadline, f"{load.count()} requests, not {count}: {load.errors}"
        time.sleep(0.05)


def test_sigkill_of_a_replica_under_load_fails_no_request(
    fleet: Fleet, demo: dict[str, Any]
) -> None:
    victim = fleet.replicas[1]
    with Load(fleet.nginx.url, demo, pinned=False) as load:
        wait_count(load, 20)  # under way
        before = load.count()
        victim.proc.kill()
        victim.proc.wait(timeout=10)
        retried = fleet.nginx.wait_for_line(victim.url.removeprefix("http://"), 30)
        after_kill = load.count()
        wait_count(load, after_kill + 50)  # and on, with one replica fewer
    print(f"\n{load.count()} requests, {load.count() - before} after the SIGKILL; nginx: {retried}")
    assert load.failures() == [], load.errors
    assert load.count() >= after_kill + 50 and after_kill >= before  # it kept answering
