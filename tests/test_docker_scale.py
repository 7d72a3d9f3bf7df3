"""The compose scale-out stack, for real, on the private Docker daemon (``make test-docker``).

``docker-compose.scale.yml`` with ``docker-compose.scale.ci.yml`` (the daemon has
the host network only: free 127.0.0.1 ports, see that file): SeaweedFS and
haproxy images built here from the service image's base, three replicas of
the service image. ``gnet train --publish --store s3://gnet/store`` on the host
publishes two versions into the stack's SeaweedFS. Then, through haproxy,
under 16 clients each time: version 2 is promoted and reaches every replica,
one replica container is killed, the object store is stopped — and no request
fails. Last, a sequence begun on one replica resumes, from its state token,
on another after the first is killed: the replicas share the
``GNET_SEQUENCE_KEY`` of ``deploy/sequence.env``, the env file the compose file
reads (the test writes a fresh key there when there is none, and removes it
again). Everything is brought down afterwards, also on failure.
"""

from __future__ import annotations

import json
import os
import secrets
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from gnet_testing.deploy import renderer
from gnet_testing.seaweedfs import free_ports
from tests import docker_support as docker
from tests.routing import Load, demo
from tests.service_fixtures import REPO, gnet
from tests.test_docker_service import docker_env

API_KEY = f"ci-{secrets.token_urlsafe(24)}"  # the stack's one caller (deploy/api-keys.json)

__all__ = ["demo", "docker_env"]
pytestmark = pytest.mark.docker

STORE = "s3://gnet/store"
AWS = {
    "AWS_ACCESS_KEY_ID": "gnet",
    "AWS_SECRET_ACCESS_KEY": "gnet-secret",
    "AWS_REGION": "us-east-1",
}


@dataclass
class Stack:
    compose: list[str]
    env: dict[str, str]
    replicas: list[str]  # http://127.0.0.1:port of gnet-1..3
    haproxy: str
    host_env: dict[str, str]  # what `gnet` on the host needs to reach the stack's store

    def container(self, service: str) -> str:
        return docker.run(self.env, *self.compose, "ps", "--quiet", service).strip()

    def haproxy_logs(self) -> str:
        return docker.run(self.env, "docker", "logs", self.container("haproxy"), check=False)

    def wait_haproxy_line(self, text: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.haproxy_logs():
            assert time.monotonic() < deadline, f"haproxy never logged {text!r}"
            time.sleep(0.5)


def gnet_on_host(stack: Stack, *args: str, timeout: float = 900) -> str:
    done = subprocess.run(
        gnet(*args), cwd=REPO, env=stack.host_env, capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, (
        f"gnet {' '.join(args)}:\n{done.stdout[-3000:]}{done.stderr[-3000:]}"
    )
    return done.stdout


@pytest.fixture(scope="module")
def stack(docker_env: dict[str, str], tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    folder = tmp_path_factory.mktemp("scale")
    weed, replicas, (proxy,) = free_ports(10), free_ports(3), free_ports(1)
    config = folder / "haproxy.cfg"
    servers = [f"127.0.0.1:{port}" for port in replicas]
    config.write_text(renderer("haproxy").render(f"127.0.0.1:{proxy}", servers))
    config.chmod(0o644)
    folder.chmod(0o755)  # the haproxy container's user reads the rendered configuration
    env = {
        **docker_env,
        "GNET_IMAGE_TAG": "ci",
        "SEAWEEDFS_IMAGE": "gnet-seaweedfs:ci",
        "HAPROXY_IMAGE": "gnet-haproxy:ci",
        "GNET_SCALE_S3_PORT": str(weed[6]),
        "GNET_SCALE_HAPROXY_CFG": str(config),
        **{f"GNET_SCALE_WEED_{i}": str(port) for i, port in enumerate(weed)},
        **{f"GNET_SCALE_PORT_{i}": str(port) for i, port in enumerate(replicas, start=1)},
    }
    env.pop("GNET_SEQUENCE_KEY", None)  # the compose file's key, not one of ours
    compose = [
        *docker.compose_command(),
        *("--project-name", f"gnet-scale-{os.getpid()}"),
        *("--file", "docker-compose.scale.yml", "--file", "docker-compose.scale.ci.yml"),
    ]
    host_env = {
        **{k: v for k, v in os.environ.items() if not k.startswith(("GNET_", "AWS_"))},
        **AWS,
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{weed[6]}",
        "GNET_DATA_DIR": os.environ.get("GNET_DATA_DIR", ""),
    }
    built = docker.build_service_image(docker_env, "gnet-service:ci")  # cached layers, if any
    print(f"service image {built['Id'][:19]}")
    key_file = REPO / "deploy" / "sequence.env"  # git-ignored; compose requires it
    made_key = not key_file.exists()
    if made_key:
        key_file.write_text(f"GNET_SEQUENCE_KEY={secrets.token_urlsafe(32)}\n")
    api_keys = REPO / "deploy" / "api-keys.json"  # git-ignored; the replicas require it
    saved_keys = api_keys.read_text() if api_keys.exists() else None
    api_keys.write_text(json.dumps({"clients": [{"client": "ci", "key": API_KEY}]}))
    try:
        print(docker.run(env, *compose, "build", "seaweedfs", "haproxy", timeout=1800)[-1500:])
        print(docker.run(env, *compose, "up", "--detach", "--no-build", timeout=600)[-2000:])
        yield Stack(
            compose, env, [f"http://{s}" for s in servers], f"http://127.0.0.1:{proxy}", host_env
        )
    finally:
        print(docker.run(env, *compose, "logs", "--tail", "20", check=False)[-8000:])
        print(docker.run(env, *compose, "down", "--volumes", timeout=300, check=False))
        if made_key:
            key_file.unlink()
        if saved_keys is None:
            api_keys.unlink()
        else:
            api_keys.write_text(saved_keys)


def serving(url: str) -> int | None:
    try:
        version: int | None = httpx.get(f"{url}/v1/models/maniac", timeout=10).json()["serving"]
    except (httpx.TransportError, KeyError, ValueError):
        return None
    return version


def wait_until(predicate: Any, what: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"never: {what}"
        time.sleep(0.25)


def store_state(url: str) -> str:
    try:
        ready = httpx.get(f"{url}/readyz", timeout=10)
    except httpx.TransportError:
        return "down"
    return str(ready.json().get("store", "")) if ready.status_code == 200 else "not ready"


def layers(env: dict[str, str], image: str) -> list[str]:
    found: list[str] = json.loads(docker.run(env, "docker", "image", "inspect", image))[0][
        "RootFS"
    ]["Layers"]
    return found


def test_every_image_of_the_stack_is_built_here_from_the_service_image_s_base(
    stack: Stack,
) -> None:
    base = layers(stack.env, stack.env.get("BASE_IMAGE", "python:3.11-slim"))
    for service, image in (
        ("seaweedfs", "gnet-seaweedfs:ci"),
        ("haproxy", "gnet-haproxy:ci"),
        ("gnet-1", "gnet-service:ci"),
    ):
        assert docker.inspect(stack.env, stack.container(service))["Config"]["Image"] == image
        assert layers(stack.env, image)[: len(base)] == base, image  # FROM ${BASE_IMAGE}


def test_scale_out_stack_promotes_survives_a_dead_replica_and_store_and_resumes_sequences(
    stack: Stack, demo: dict[str, Any], data_root: Path, tmp_path: Path
) -> None:
    # two versions, published into the stack's SeaweedFS by `gnet train` on the host
    for n, alias in enumerate((["--alias", "production"], [])):
        gnet_on_host(
            stack,
            *("train", "--dataset", "maniac", "--epochs", "2", "--no-progress"),
            *("--data-dir", str(data_root), "--out", str(tmp_path / f"run-{n}")),
            *("--publish", "maniac", "--store", STORE, *alias),
        )
    for service in ("gnet-1", "gnet-2", "gnet-3"):
        record = docker.wait_healthy(stack.env, stack.container(service), timeout=300)
        assert record["HostConfig"]["ReadonlyRootfs"] is True
    wait_until(
        lambda: httpx.get(f"{stack.haproxy}/v2/health/ready", timeout=10).status_code == 200,
        "haproxy routes to a ready replica",
        60,
    )
    assert [serving(url) for url in stack.replicas] == [1, 1, 1]

    # promotion under load reaches every replica
    with Load(stack.haproxy, demo, pinned=True, api_key=API_KEY) as load:
        wait_until(lambda: load.count() >= 20, "requests under way", 60)
        gnet_on_host(stack, "store", "promote", "maniac", "2", "--store", STORE, timeout=120)
        wait_until(lambda: all(serving(u) == 2 for u in stack.replicas), "all serve 2", 120)
        settled = load.count()
        wait_until(lambda: load.count() >= settled + 20, "requests on version 2", 60)
    print(f"\npromotion: {load.count()} requests, 0 allowed to fail")
    assert load.failures() == [], load.errors
    for client in load.results:  # each client pinned to one replica: never back to 1
        versions = [v or 0 for _, v in client]
        assert versions == sorted(versions), versions

    # one replica container killed under load
    with Load(stack.haproxy, demo, pinned=False, api_key=API_KEY) as load:
        wait_until(lambda: load.count() >= 20, "requests under way", 60)
        docker.run(stack.env, "docker", "kill", stack.container("gnet-2"))
        stack.wait_haproxy_line("gnet/gnet-2 is DOWN", 60)
        after = load.count()
        wait_until(lambda: load.count() >= after + 20, "requests after the kill", 60)
    print(f"replica killed: {load.count()} requests")
    assert load.failures() == [], load.errors
    live = [stack.replicas[0], stack.replicas[2]]

    # the object store stopped: the replicas answer from their caches, and say so
    docker.run(stack.env, *stack.compose, "stop", "seaweedfs", timeout=120)
    for url in live:
        wait_until(lambda u=url: store_state(u).startswith("unavailable"), f"{url} offline", 60)
    with Load(stack.haproxy, demo, pinned=False, api_key=API_KEY) as load:
        wait_until(lambda: load.count() >= 40, "requests with the store down", 60)
    print(f"object store stopped: {load.count()} requests")
    assert load.failures() == [], load.errors

    # a sequence resumes on another replica from its token (the compose file's shared key)
    keyframes = demo["keyframes"]
    path = "/v1/models/maniac/sequences/resume-me"
    keyed = {"X-API-Key": API_KEY}
    first = httpx.post(
        f"{live[0]}{path}",
        json={"keyframes": keyframes[:4], "start": True},
        headers=keyed,
        timeout=60,
    )
    assert first.status_code == 200, first.text
    docker.run(stack.env, "docker", "kill", stack.container("gnet-1"))
    stack.wait_haproxy_line("gnet_sequences/gnet-1 is DOWN", 60)
    body = {"keyframes": keyframes[4:8], "start": True, "state": first.json()["state"]}
    resumed = httpx.post(f"{stack.haproxy}{path}", json=body, headers=keyed, timeout=60)
    assert resumed.status_code == 200, resumed.text
    whole = httpx.post(
        f"{live[1]}/v1/models/maniac/sequences/whole",
        json={"keyframes": keyframes[:8], "start": True},
        headers=keyed,
        timeout=60,
    )
    assert whole.status_code == 200, whole.text
    assert resumed.json()["step"] == whole.json()["step"] == 8
    assert resumed.json()["version"] == whole.json()["version"] == 2
    got, want = resumed.json()["recognition"], whole.json()["recognition"]
    assert got["label"] == want["label"]
    for label, p in want["probabilities"].items():
        assert abs(got["probabilities"][label] - p) < 1e-5
