"""Shared fixtures of the service tests: a store trained by the project's own
commands, and ``gnet serve`` running as a real uvicorn process.

Several test modules import these fixtures; pytest would then run a session
fixture once per importing module, so the expensive parts (training, a
server) are memoised in ``_shared`` and built once per session.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from model_store import ModelStore
from scene_graph import InputSpec

REPO = Path(__file__).resolve().parents[1]
TOKEN = "test-admin-token-0123456789"
_shared: dict[str, Any] = {}


def gnet(*args: str) -> list[str]:
    return [sys.executable, "-m", "gnet_cli", *args]


def train_command(
    dataset: str, epochs: int, data_root: Path, out: Path, store: Path, alias: str | None = None
) -> list[str]:
    """``gnet train`` of a short run, published to ``store`` (and ``alias``)."""
    command = gnet(
        "train",
        *("--dataset", dataset, "--epochs", str(epochs), "--no-progress"),
        *("--data-dir", str(data_root), "--out", str(out)),
        *("--publish", dataset, "--store", str(store)),
    )
    return command + (["--alias", alias] if alias else [])


@pytest.fixture(scope="session")
def trained_store(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    """MANIAC and MSRC-9 trained for 2 epochs and published as production by ``gnet train``.

    The two trainings run side by side (each publishes into the same store,
    which the store's locking allows).
    """
    if "store" in _shared:
        return Path(_shared["store"])
    root = tmp_path_factory.mktemp("service")
    store = root / "store"
    jobs = {
        dataset: subprocess.Popen(
            train_command(dataset, 2, data_root, root / f"run-{dataset}", store, "production"),
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for dataset in ("maniac", "msrc9")
    }
    for dataset, job in jobs.items():
        output, _ = job.communicate(timeout=900)
        assert job.returncode == 0, f"gnet train --dataset {dataset} failed:\n{output[-4000:]}"
    _shared["store"] = store
    return store


def copy_store(source: Path, target: Path) -> Path:
    """A private copy of a store, for tests that move aliases or publish."""
    shutil.copytree(source, target, ignore=shutil.ignore_patterns(".lock"))
    return target


class Server:
    """``gnet serve --port 0`` in a subprocess; its JSON log lines are collected."""

    def __init__(self, store: Path | str, *, wait: bool = True, **settings: str) -> None:
        env = {k: v for k, v in os.environ.items() if not k.startswith("GNET_")}
        env.update(
            GNET_STORE=str(store),
            GNET_ADMIN_TOKEN=TOKEN,
            GNET_RELOAD_INTERVAL_S="0.2",
            GNET_RELOAD_RETRY_S="3600",
            GNET_ORT_THREADS="1",
            GNET_GRPC_PORT="0",
        )
        env.update({f"GNET_{k.upper()}": v for k, v in settings.items()})
        self.lines: list[dict[str, Any]] = []
        self.started = time.perf_counter()
        self.proc = subprocess.Popen(
            gnet("serve", "--port", "0"),
            cwd=REPO,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        listening = self.wait_for_log(lambda line: line.get("event") == "listening", 60)
        self.url = f"http://{listening['host']}:{listening['port']}"
        if wait:
            self.wait_ready(90)
        self.ready_after = time.perf_counter() - self.started

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            try:
                self.lines.append(json.loads(raw))
            except ValueError:
                self.lines.append({"message": raw.rstrip("\n"), "unstructured": True})

    def wait_for_log(self, predicate: Any, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        exited = False
        while time.monotonic() < deadline and not exited:
            exited = self.proc.poll() is not None
            if exited:
                self._reader.join(timeout=5)  # the last lines, once the pipe closes
            for line in list(self.lines):
                if predicate(line):
                    return line
            time.sleep(0.05)
        tail = "\n".join(str(line) for line in self.lines[-30:])
        raise AssertionError(f"server log never showed the expected line:\n{tail}")

    def wait_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, f"server exited: {self.lines[-20:]}"
            try:
                if httpx.get(f"{self.url}/readyz", timeout=5).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise AssertionError(f"server not ready after {timeout} s: {self.lines[-20:]}")

    def stop(self) -> int:
        self.proc.terminate()
        try:
            return self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(timeout=15)


@pytest.fixture(scope="session")
def server(trained_store: Path) -> Iterator[Server]:
    """One server over the trained store, shared by the read-only tests."""
    if "server" not in _shared:
        _shared["server"] = Server(trained_store)
        owner = True
    else:
        owner = False
    yield _shared["server"]
    if owner:
        _shared.pop("server").stop()


@pytest.fixture
def client(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=60) as http:
        yield http


def error_of(response: httpx.Response) -> dict[str, Any]:
    """The ``detail`` of the one error shape, after checking the shape itself."""
    body = response.json()
    assert set(body) == {"error", "detail"}, body
    detail = body["detail"]
    assert isinstance(body["error"], str) and body["error"] == detail["message"]
    assert set(detail) == {"status", "code", "message", "field", "allowed", "request_id"}
    assert detail["status"] == response.status_code
    assert detail["request_id"] == response.headers["x-request-id"]
    return dict(detail)


def evaluate_offline(store: Path, data_root: Path, name: str = "maniac") -> dict[str, Any]:
    """The published MANIAC model evaluated offline (torch) on every test window."""
    from training.checkpoint import load_checkpoint
    from training.data.maniac import load_maniac
    from training.data.windows import make_windows
    from training.evaluate import predict

    found = ModelStore(store).load(name)
    assert found.path is not None  # a folder store
    model, spec, _ = load_checkpoint(found.path)
    assert spec == InputSpec(**found.manifest.input_spec)
    sequences = load_maniac(data_root)["test"]
    windows = make_windows(sequences, spec, found.manifest.classes["recognition"])
    return {
        "model": model,
        "spec": spec,
        "version": found.version,
        "classes": found.manifest.classes,
        "sequences": sequences,
        "windows": windows,
        "probabilities": predict(model, windows).probabilities,
    }


def window_request(offline: dict[str, Any], i: int, whole: bool = True) -> dict[str, Any]:
    """What a live client sends for window i: its sequence up to the window's end
    (``whole``), or just the window's keyframes."""
    window = offline["windows"][i]
    sequence = offline["sequences"][window.sequence_index].sequence
    keyframes = sequence.model_dump(mode="json")["keyframes"]
    return {"keyframes": keyframes[0 if whole else window.start : window.stop]}


def head_probabilities(result: dict[str, Any], head: str, classes: list[str]) -> np.ndarray:
    return np.array([result[head]["probabilities"][c] for c in classes])


def assert_batches_match_offline(client: httpx.Client, offline: dict[str, Any]) -> None:
    """Every test window through ``/predict/batch`` (64 a call, windows as sent
    by a client): the probabilities of both heads equal the offline ones."""
    total, classes = len(offline["windows"]), offline["classes"]
    for start in range(0, total, 64):
        chosen = range(start, min(start + 64, total))
        response = client.post(
            "/v1/models/maniac/predict/batch",
            json={"instances": [window_request(offline, i, whole=False) for i in chosen]},
        )
        assert response.status_code == 200, response.text
        body = response.json()
        assert body["version"] == offline["version"] and len(body["results"]) == len(chosen)
        for i, result in zip(chosen, body["results"], strict=True):
            for head in ("recognition", "prediction"):
                np.testing.assert_allclose(
                    head_probabilities(result, head, classes[head]),
                    offline["probabilities"][head][i],
                    atol=1e-5,
                    rtol=0,
                )


@asynccontextmanager
async def in_process_client(settings: Any) -> AsyncIterator[httpx.AsyncClient]:
    """A client of ``create_app(settings)`` run in this process (lifespan
    included), once ``/readyz`` answers 200 or 10 s have passed."""
    from service.app import create_app

    app = create_app(settings)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://gnet") as client:
            for _ in range(200):
                if (await client.get("/readyz")).status_code == 200:
                    break
                await asyncio.sleep(0.05)
            yield client
