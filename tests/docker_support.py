"""Docker for the container tests: the private daemon, the image, containers, compose.

No registry is reachable on the CI machines, so ``../shared/tools/docker-local``
(setting ``GNET_DOCKER_LOCAL``) provides a private daemon without a bridge
network and a local ``python:3.11-slim`` stand-in: builds and containers use
the host network, and the service binds loopback only. Every command's output
goes to the test log, which is how CI shows the image built and the container
healthy. Whatever is started here is removed again, also when a test fails.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SERVICE_DOCKERFILE = "docker/service.Dockerfile"


def docker_local_path() -> Path:
    default = REPO.parent / "shared" / "tools" / "docker-local"
    path = Path(os.environ.get("GNET_DOCKER_LOCAL") or default)
    if not path.is_file():
        raise AssertionError(
            f"docker-local not found at {path}: the container tests need it "
            "(set GNET_DOCKER_LOCAL to its path)"
        )
    return path


def start_daemon() -> tuple[dict[str, str], bool]:
    """``docker-local up``: the environment its ``export`` lines set, and whether
    this call started the daemon (so the caller knows to stop it)."""
    tool = docker_local_path()
    was_running = subprocess.run([tool, "status"], capture_output=True).returncode == 0
    up = subprocess.run([tool, "up"], capture_output=True, text=True, timeout=900)
    print(up.stderr, end="")
    if up.returncode != 0:
        raise AssertionError(f"docker-local up failed ({up.returncode}):\n{up.stderr[-4000:]}")
    env = dict(os.environ)
    for line in up.stdout.splitlines():
        if line.startswith("export ") and "=" in line:
            key, value = line.removeprefix("export ").split("=", 1)
            env[key.strip()] = value.strip().strip("'\"")
    assert "DOCKER_HOST" in env, f"docker-local printed no DOCKER_HOST:\n{up.stdout}"
    return env, not was_running


def stop_daemon() -> None:
    subprocess.run([docker_local_path(), "down"], capture_output=True, timeout=120)


def run(env: dict[str, str], *args: str, timeout: float = 120, check: bool = True) -> str:
    """Run a command (``docker …``, ``docker-compose …``); its output, echoed to the log."""
    done = subprocess.run(
        list(args),
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    output = done.stdout + done.stderr
    if check and done.returncode != 0:
        raise AssertionError(f"{' '.join(args)} failed ({done.returncode}):\n{output[-6000:]}")
    return output


def compose_command() -> list[str]:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return ["docker", "compose"]


def build_service_image(env: dict[str, str], tag: str) -> dict[str, Any]:
    """``docker build`` of the service image; its ``docker image inspect`` record."""
    started = time.perf_counter()
    output = run(
        env,
        "docker",
        "build",
        "--network",
        "host",
        "--build-arg",
        f"BASE_IMAGE={env.get('BASE_IMAGE', 'python:3.11-slim')}",
        "--file",
        SERVICE_DOCKERFILE,
        "--tag",
        tag,
        ".",
        timeout=1800,
    )
    print("\n".join(output.splitlines()[-4:]))
    info: dict[str, Any] = json.loads(run(env, "docker", "image", "inspect", tag))[0]
    print(
        f"image {tag} built in {time.perf_counter() - started:.0f} s: "
        f"{info['Size'] / 1e6:.0f} MB ({info['Size'] / 2**20:.0f} MiB)"
    )
    return info


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def inspect(env: dict[str, str], container: str) -> dict[str, Any]:
    record: dict[str, Any] = json.loads(run(env, "docker", "inspect", container))[0]
    return record


def wait_healthy(env: dict[str, str], container: str, timeout: float = 180) -> dict[str, Any]:
    """Poll the container's health until ``healthy``; its inspect record then."""
    deadline = time.monotonic() + timeout
    started = time.monotonic()
    status = "unknown"
    while time.monotonic() < deadline:
        state = inspect(env, container)["State"]
        status = state.get("Health", {}).get("Status", "none")
        if status == "healthy":
            print(f"container {container} healthy after {time.monotonic() - started:.1f} s")
            return inspect(env, container)
        if not state["Running"]:
            break
        time.sleep(0.5)
    logs = run(env, "docker", "logs", "--tail", "60", container, check=False)
    health = inspect(env, container)["State"].get("Health")
    raise AssertionError(f"container {container} is {status}, not healthy: {health}\n{logs}")
