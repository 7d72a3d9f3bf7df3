"""The service image, built and run: ``make test-docker`` (CI runs it after ``make test``).

The image is built from ``docker/service.Dockerfile`` and run against a store
trained and published by ``gnet train`` on the host, mounted read-only. The
container must turn ``healthy`` by its own ``HEALTHCHECK``, answer real MANIAC
windows exactly as the torch model does in-process, pick up a promotion made
on the host within its reload interval without a restart, and the compose
stack (with ``docker-compose.ci.yml``) must come up ready. Everything is torn
down afterwards, also on failure.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from tests import docker_support as docker
from tests.service_fixtures import (
    TOKEN,
    assert_batches_match_offline,
    copy_store,
    error_of,
    evaluate_offline,
    gnet,
    head_probabilities,
    train_command,
    trained_store,
    window_request,
)

__all__ = ["trained_store"]
pytestmark = pytest.mark.docker

IMAGE = "gnet-service:ci"
IMAGE_LIMIT_BYTES = 400 * 10**6
RELOAD_INTERVAL_S = 1.0
# A promotion is seen at the next poll; loading, verifying and warming the new
# version comes on top of the interval (well under a second for these models).
LOAD_ALLOWANCE_S = 5.0


@pytest.fixture(scope="module")
def docker_env() -> Iterator[dict[str, str]]:
    env, started = docker.start_daemon()
    yield env
    if started:
        docker.stop_daemon()


@pytest.fixture(scope="module")
def image(docker_env: dict[str, str]) -> Iterator[dict[str, Any]]:
    yield docker.build_service_image(docker_env, IMAGE)


@pytest.fixture(scope="module")
def store(trained_store: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A private copy (this module promotes in it), readable by the container's user."""
    root = tmp_path_factory.mktemp("docker")
    root.chmod(0o755)
    return copy_store(trained_store, root / "store")


class Container:
    """``docker run`` of the service image with the host network on a free port."""

    def __init__(self, env: dict[str, str], store: Path) -> None:
        self.env, self.port = env, docker.free_port()
        self.name = f"gnet-ci-service-{os.getpid()}"
        self.url = f"http://127.0.0.1:{self.port}"
        docker.run(env, "docker", "rm", "--force", self.name, check=False)
        self.id = docker.run(
            env,
            "docker",
            "run",
            "--detach",
            "--name",
            self.name,
            "--network",
            "host",
            "--volume",
            f"{store}:/models:ro",
            "--env",
            "GNET_HOST=127.0.0.1",
            "--env",
            f"GNET_PORT={self.port}",
            "--env",
            "GNET_GRPC_PORT=0",  # host network: any free port for gRPC
            "--env",
            f"GNET_ADMIN_TOKEN={TOKEN}",
            "--env",
            f"GNET_RELOAD_INTERVAL_S={RELOAD_INTERVAL_S}",
            IMAGE,
        ).strip()

    def remove(self) -> None:
        print(docker.run(self.env, "docker", "logs", "--tail", "15", self.name, check=False))
        docker.run(self.env, "docker", "rm", "--force", self.name, check=False)


@pytest.fixture(scope="module")
def container(
    docker_env: dict[str, str], image: dict[str, Any], store: Path
) -> Iterator[Container]:
    running = Container(docker_env, store)
    try:
        docker.wait_healthy(docker_env, running.name)
        yield running
    finally:
        running.remove()


@pytest.fixture(scope="module")
def client(container: Container) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=container.url, timeout=60) as http:
        yield http


def test_image_holds_only_the_serving_stack(docker_env: dict[str, str], image: dict[str, Any]):
    print(f"service image: {image['Size'] / 1e6:.0f} MB")
    assert image["Size"] <= IMAGE_LIMIT_BYTES, f"{image['Size'] / 1e6:.0f} MB > 400 MB"
    config = image["Config"]
    assert config["User"] not in ("", "0", "root"), config["User"]
    assert config["Healthcheck"]["Test"] == ["CMD", "python", "-m", "service.healthcheck"]
    assert "GNET_HOST=0.0.0.0" in config["Env"] and "GNET_PORT=8000" in config["Env"]
    found = docker.run(
        docker_env,
        "docker",
        "run",
        "--rm",
        "--network",
        "host",
        "--entrypoint",
        "python",
        IMAGE,
        "-c",
        "import importlib.util as u; "
        "import boto3; "
        "boto3.client('s3', region_name='us-east-1', endpoint_url='http://127.0.0.1:9'); "
        "print([m for m in ('torch', 'torch_geometric', 'training', 'onnxruntime', 'fastapi', "
        "'grpc', 'boto3') if u.find_spec(m)])",
    )
    last = found.strip().splitlines()[-1]
    assert last == "['onnxruntime', 'fastapi', 'grpc', 'boto3']", found


def test_container_is_healthy_non_root_with_a_read_only_store(
    docker_env: dict[str, str], container: Container, client: httpx.Client
):
    record = docker.inspect(docker_env, container.name)
    assert record["State"]["Health"]["Status"] == "healthy"
    mounts = {m["Destination"]: m for m in record["Mounts"]}
    assert mounts["/models"]["RW"] is False
    uid = docker.run(docker_env, "docker", "exec", container.name, "id", "-u").strip()
    assert uid != "0"
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["models"] == {"maniac": 1, "msrc9": 1}


def test_container_predictions_match_the_in_process_model(
    client: httpx.Client, store: Path, data_root: Path
):
    """Every MANIAC test window, in batches of 64, plus single predicts: the
    container's probabilities equal the torch model evaluated in-process."""
    offline = evaluate_offline(store, data_root)
    assert_batches_match_offline(client, offline)
    classes, total = offline["classes"], len(offline["windows"])
    labels = []
    for i in range(0, total, 31):
        body = client.post("/v1/models/maniac/predict", json=window_request(offline, i)).json()
        got = head_probabilities(body, "recognition", classes["recognition"])
        np.testing.assert_allclose(got, offline["probabilities"]["recognition"][i], atol=1e-5)
        labels.append(body["recognition"]["label"])
    print(f"{total} windows from the container match in-process torch; e.g. {labels[:5]}")


def test_admin_alias_change_on_a_read_only_store_is_a_clear_503(client: httpx.Client):
    response = client.put(
        "/v1/models/maniac/aliases/staging",
        json={"version": 1},
        headers={"Authorization": f"Bearer {TOKEN}"},
    )
    assert response.status_code == 503, response.text
    detail = error_of(response)
    assert detail["code"] == "store_unwritable" and "/models" in detail["message"]


def test_promotion_on_the_host_is_served_without_restart(
    docker_env: dict[str, str],
    container: Container,
    client: httpx.Client,
    store: Path,
    data_root: Path,
    tmp_path: Path,
):
    """Train and publish msrc9:2 on the host, promote it with ``gnet store``: the
    running container serves it within the reload interval, not restarted."""
    before = docker.inspect(docker_env, container.name)["State"]
    trained = subprocess.run(
        train_command("msrc9", 2, data_root, tmp_path / "run", store),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert trained.returncode == 0, trained.stdout[-3000:] + trained.stderr[-3000:]
    assert client.get("/v1/models/msrc9").json()["serving"] == 1  # production is still 1
    promoted = subprocess.run(
        gnet("store", "promote", "msrc9", "2", "--alias", "production", "--store", str(store)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert promoted.returncode == 0, promoted.stderr
    moved = time.monotonic()
    serving, waited = 1, 0.0
    while waited < RELOAD_INTERVAL_S + LOAD_ALLOWANCE_S:
        serving = client.get("/v1/models/msrc9").json()["serving"]
        waited = time.monotonic() - moved
        if serving == 2:
            break
        time.sleep(0.05)
    print(f"promotion served by the container after {waited:.2f} s")
    assert serving == 2, f"still serving msrc9:{serving} {waited:.1f} s after the promotion"
    graph = {
        "keyframes": [
            {
                "nodes": [{"id": 0, "label": "3"}, {"id": 1, "label": "7"}],
                "edges": [{"source": 0, "target": 1, "relation": "adjacent"}],
            }
        ]
    }
    answer = client.post("/v1/models/msrc9/predict", json=graph)
    assert answer.status_code == 200 and answer.json()["version"] == 2, answer.text
    after = docker.inspect(docker_env, container.name)["State"]
    assert after["StartedAt"] == before["StartedAt"] and after["Running"]
    assert docker.inspect(docker_env, container.name)["RestartCount"] == 0


@pytest.fixture
def compose_stack(
    docker_env: dict[str, str], image: dict[str, Any], store: Path
) -> Iterator[tuple[list[str], dict[str, str], str]]:
    port = docker.free_port()
    env = {
        **docker_env,
        "GNET_STORE_DIR": str(store),
        "GNET_PORT": str(port),
        "GNET_IMAGE_TAG": "ci",
    }
    compose = [
        *docker.compose_command(),
        "--project-name",
        f"gnet-ci-{os.getpid()}",
        "--file",
        "docker-compose.yml",
        "--file",
        "docker-compose.ci.yml",
    ]
    try:
        print(docker.run(env, *compose, "up", "--detach", "--build", timeout=1800)[-2000:])
        yield compose, env, f"http://127.0.0.1:{port}"
    finally:
        print(docker.run(env, *compose, "logs", "--tail", "15", check=False))
        print(docker.run(env, *compose, "down", "--volumes", check=False))


def test_compose_stack_comes_up_ready(compose_stack: tuple[list[str], dict[str, str], str]):
    compose, env, url = compose_stack
    container = docker.run(env, *compose, "ps", "--quiet", "service").strip()
    assert container, "compose started no service container"
    record = docker.wait_healthy(env, container)
    assert record["HostConfig"]["RestartPolicy"]["Name"] == "unless-stopped"
    assert record["HostConfig"]["NetworkMode"] == "host"
    assert record["HostConfig"]["ReadonlyRootfs"] is True
    assert {m["Destination"]: m["RW"] for m in record["Mounts"]}["/models"] is False
    ready = httpx.get(f"{url}/readyz", timeout=10)
    assert ready.status_code == 200, ready.text
    assert set(ready.json()["models"]) == {"maniac", "msrc9"}
    print(f"compose stack ready at {url}: {ready.json()}")
