"""Hot reload on a private copy of the store: promotion under load, and a corrupted version.

16 clients post predictions while a new version is promoted through the
admin endpoint: no request may fail, and each client must see the version
change exactly once, never back. Then a version with one flipped byte in its
model.onnx is promoted behind the service's back (through the store, as
``gnet store promote`` would): the watcher must refuse it, keep serving the
old version and count the failure in /metrics.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families

from model_store import ChecksumMismatchError, ModelStore, copy_version
from model_store._fs import locked
from tests.service_fixtures import (
    REPO,
    TOKEN,
    Server,
    copy_store,
    error_of,
    gnet,
    trained_store,
)

__all__ = ["trained_store"]

CLIENTS = 16


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> dict[str, Any]:
    """A real MANIAC demo as request JSON, written by ``gnet export-demo``."""
    out = tmp_path_factory.mktemp("demo") / "chopping.json"
    subprocess.run(
        gnet("export-demo", "Chopping_14", "--out", str(out), "--data-dir", str(data_root)),
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    body: dict[str, Any] = json.loads(out.read_text())
    return body


@pytest.fixture(scope="module")
def mutable(
    trained_store: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[tuple[Server, ModelStore]]:
    root = copy_store(trained_store, tmp_path_factory.mktemp("reload") / "store")
    server = Server(root, models="maniac")
    yield server, ModelStore(root)
    # uvicorn shuts down gracefully on SIGTERM, then re-raises it (exit status -15).
    assert server.stop() in (0, -15)
    server.wait_for_log(lambda line: line.get("message") == "Application shutdown complete.", 1)


def metric(server: Server, name: str, **labels: str) -> float:
    text = httpx.get(f"{server.url}/metrics").text
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return float(sample.value)
    return 0.0


def serving(server: Server) -> int:
    version: int = httpx.get(f"{server.url}/v1/models/maniac").json()["serving"]
    return version


def test_promotion_under_load_is_seamless(
    mutable: tuple[Server, ModelStore], demo: dict[str, Any]
) -> None:
    server, store = mutable
    before = serving(server)
    new = copy_version(store, store, "maniac", before).version
    # Published but not promoted: the default stays, the new version answers when asked.
    time.sleep(0.5)
    url = f"{server.url}/v1/models/maniac/predict"
    assert httpx.post(url, json=demo).json()["version"] == before
    assert httpx.post(f"{url}?version={new}", json=demo).json()["version"] == new
    assert httpx.post(f"{url}?alias=latest", json=demo).json()["version"] == new

    seen: list[list[tuple[int, int | None]]] = [[] for _ in range(CLIENTS)]
    stop = threading.Event()

    def client(i: int) -> None:
        with httpx.Client(timeout=30) as http:
            deadline = time.monotonic() + 60  # bounded even if the test goes wrong
            while not stop.is_set() and time.monotonic() < deadline:
                response = http.post(url, json=demo)
                ok = response.status_code == 200
                seen[i].append((response.status_code, response.json()["version"] if ok else None))

    def wait_until(predicate: Any, timeout: float = 30) -> None:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            time.sleep(0.05)

    threads = [threading.Thread(target=client, args=(i,)) for i in range(CLIENTS)]
    for thread in threads:
        thread.start()
    try:
        wait_until(lambda: all(len(s) >= 5 for s in seen))
        promoted = httpx.put(
            f"{server.url}/v1/models/maniac/aliases/production",
            json={"version": new},
            headers={"Authorization": f"Bearer {TOKEN}"},
            timeout=60,
        )
        assert promoted.status_code == 200, promoted.text
        assert promoted.json() == {
            "model": "maniac",
            "alias": "production",
            "version": new,
            "previous": before,
            "serving": new,
        }
        wait_until(lambda: all(sum(v == new for _, v in s) >= 5 for s in seen))
    finally:
        stop.set()
        for thread in threads:
            thread.join(timeout=90)
    statuses = [status for s in seen for status, _ in s]
    assert statuses and all(status == 200 for status in statuses), sorted(set(statuses))
    for i, s in enumerate(seen):
        versions = [v for _, v in s]
        changes = sum(a != b for a, b in itertools.pairwise(versions))
        assert (versions[0], versions[-1], changes) == (before, new, 1), (i, versions)
    print(f"\n{len(statuses)} requests from {CLIENTS} clients, none failed")


def test_corrupted_version_is_refused_and_the_old_one_keeps_serving(
    mutable: tuple[Server, ModelStore], demo: dict[str, Any]
) -> None:
    server, store = mutable
    good = serving(server)
    bad = copy_version(store, store, "maniac", good).version
    onnx = store.root / "maniac" / "versions" / str(bad) / "model.onnx"
    data = bytearray(onnx.read_bytes())
    data[len(data) // 2] ^= 0xFF
    onnx.write_bytes(bytes(data))
    failures = {"model": "maniac", "version": str(bad), "reason": "ChecksumMismatchError"}
    assert metric(server, "gnet_model_load_failures_total", **failures) == 0

    # `gnet store promote` now refuses a corrupt version, so the alias is moved the way a
    # disk that rots after a promotion would leave it: behind the verification's back
    with pytest.raises(ChecksumMismatchError):
        store.promote("maniac", bad)
    with locked(store.root / "maniac"):
        store._change("maniac", "production", bad, "rot")
    deadline = time.monotonic() + 20
    while metric(server, "gnet_model_load_failures_total", **failures) < 1:
        assert time.monotonic() < deadline, "the watcher never tried the corrupted version"
        time.sleep(0.1)

    url = f"{server.url}/v1/models/maniac/predict"
    for _ in range(5):
        response = httpx.post(url, json=demo)
        assert response.status_code == 200 and response.json()["version"] == good
    info = httpx.get(f"{server.url}/v1/models/maniac").json()
    assert info["serving"] == good and info["aliases"]["production"] == bad
    assert httpx.get(f"{server.url}/readyz").status_code == 200
    assert metric(server, "gnet_model_serving_version", model="maniac") == good
    assert metric(server, "gnet_model_loads_total", version=str(bad), outcome="failed") == 1
    logged = server.wait_for_log(
        lambda line: line.get("level") == "error" and line.get("version") == str(bad), 5
    )
    assert "model.onnx" in logged["message"]  # the details: in the log

    explicit = httpx.post(f"{url}?version={bad}", json=demo)
    message = error_of(explicit)["message"]  # the kind only: no paths, no bucket keys
    assert explicit.status_code == 503 and "ChecksumMismatchError" in message
    assert "model.onnx" not in message
    refused = httpx.put(
        f"{server.url}/v1/models/maniac/aliases/staging",
        json={"version": bad},
        headers={"Authorization": f"Bearer {TOKEN}"},
    )
    assert refused.status_code == 409 and error_of(refused)["code"] == "integrity_error"
    assert "staging" not in store.aliases("maniac")
    store.promote("maniac", good)
