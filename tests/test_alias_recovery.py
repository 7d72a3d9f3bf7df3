"""An unreadable ``aliases.json`` met as a user meets it, ``gnet serve`` over a real store
(issue 35): the version the history promoted serves from the start, the aliases last read
are kept while the server runs, and one model's bad aliases stop neither the other models'
refresh nor answer an alias PUT with a 500 — on the folder store and on SeaweedFS.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from model_store import ModelStore, Store, copy_version
from tests.routing import demo
from tests.service_fixtures import TOKEN, Server, copy_store, error_of, trained_store
from tests.store_backends import Backend, FolderBackend, S3Backend

__all__ = ["demo", "trained_store"]

ADMIN = {"authorization": f"Bearer {TOKEN}"}
GARBAGE = b"garbage {"


def _backend(kind: str, tmp_path: Path, request: pytest.FixtureRequest) -> Backend:
    if kind == "folder":
        return FolderBackend(tmp_path)
    request.getfixturevalue("seaweedfs")  # AWS_* point at it, for this process and the server
    return S3Backend()


def _store(backend: Backend, trained_store: Path, names: tuple[str, ...], versions: int) -> Store:
    """``versions`` verified versions of each model, production → 1 (logged in the history)."""
    if isinstance(backend, FolderBackend):
        store: Store = ModelStore(copy_store(trained_store, backend.tmp / "store"))
        for name in names:
            for _ in range(versions - 1):
                copy_version(store, store, name, 1)
    else:
        store = backend.new("recovery")
        trained = ModelStore(trained_store)
        for name in names:
            for _ in range(versions):
                copy_version(trained, store, name, 1)
            store.promote(name, 1)
    for name in names:
        assert store.versions(name) == list(range(1, versions + 1))
        assert store.aliases(name) == {"production": 1}
    return store


def _model(server: Server, name: str = "maniac") -> dict[str, Any]:
    info: dict[str, Any] = httpx.get(f"{server.url}/v1/models/{name}", timeout=10).json()
    return info


@pytest.mark.parametrize("kind", ["folder", "s3"])
def test_a_garbage_aliases_json_at_start_serves_the_version_the_history_promoted(
    kind: str,
    trained_store: Path,
    tmp_path: Path,
    request: pytest.FixtureRequest,
    demo: dict[str, Any],
) -> None:
    """production → 1, version 2 verified, aliases.json garbage before ``gnet serve``
    starts: before, nothing had been read yet and the latest version, 2, answered."""
    backend = _backend(kind, tmp_path, request)
    store = _store(backend, trained_store, ("maniac",), versions=2)
    backend.put(store, "maniac/aliases.json", GARBAGE)
    server = Server(store.url, wait=False, models="maniac")
    try:
        server.wait_ready(90)
        info = _model(server)
        assert (info["serving"], info["aliases"]) == (1, {"production": 1}), info
        assert "aliases.json cannot be read" in info["problem"], info
        assert "the aliases replayed from the store's history" in info["problem"], info
        ready = httpx.get(f"{server.url}/readyz", timeout=10).json()
        assert ready["models"] == {"maniac": 1}, ready
        assert "from the store's history" in ready["degraded"]["maniac"], ready
        answer = httpx.post(f"{server.url}/v1/models/maniac/predict", json=demo, timeout=60)
        assert answer.status_code == 200 and answer.json()["version"] == 1, answer.text
    finally:
        server.stop()


def test_while_running_a_garbled_aliases_json_keeps_the_aliases_last_read(
    trained_store: Path, tmp_path: Path
) -> None:
    """Read fine at the start, then garbled under the running server (and, next, the
    history too, so that nothing but the aliases last read still names version 1)."""
    backend = FolderBackend(tmp_path)
    store = _store(backend, trained_store, ("maniac",), versions=2)
    server = Server(store.url, models="maniac")
    try:
        assert (_model(server)["serving"], _model(server)["problem"]) == (1, None)
        backend.put(store, "maniac/aliases.json", GARBAGE)
        deadline = time.monotonic() + 20
        while (info := _model(server))["problem"] is None:  # the next refresh (every 0.2 s)
            assert time.monotonic() < deadline, "the garbled aliases.json was never noticed"
            time.sleep(0.1)
        assert "keeping the aliases last read {'production': 1}" in info["problem"], info
        assert (info["serving"], info["aliases"]) == (1, {"production": 1}), info
        history = backend.get(store, "maniac/history.jsonl")
        assert history is not None
        backend.put(store, "maniac/history.jsonl", b"garbage\n" + history)
        watched = time.monotonic() + 5  # time enough to load 2 after many refreshes
        while time.monotonic() < watched:
            info = _model(server)
            assert (info["serving"], info["aliases"]) == (1, {"production": 1}), info
            time.sleep(0.2)
        assert not [line for line in server.lines if "serving maniac:2" in line.get("message", "")]
    finally:
        server.stop()


def test_a_deeply_nested_s3_aliases_json_stops_neither_the_other_models_nor_a_put(
    trained_store: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    """``[`` × 100 000 raised RecursionError, which no one caught: the first refresh
    stopped at maniac (refreshed first), msrc9 was never read, /readyz stayed 503."""
    backend = _backend("s3", tmp_path, request)
    store = _store(backend, trained_store, ("maniac", "msrc9"), versions=1)
    assert store.models() == ["maniac", "msrc9"]
    backend.put(store, "maniac/aliases.json", b"[" * 100_000)
    server = Server(store.url, wait=False)
    try:
        server.wait_ready(90)
        ready = httpx.get(f"{server.url}/readyz", timeout=10).json()
        assert ready["models"] == {"maniac": 1, "msrc9": 1}, ready
        assert list(ready["degraded"]) == ["maniac"], ready
        assert _model(server, "msrc9")["serving"] == 1
        put = _promote(server, 1)
        assert put.status_code == 409, put.text
        assert "aliases.json is not a valid alias object" in error_of(put)["message"], put.text
    finally:
        server.stop()


def _promote(server: Server, version: int) -> httpx.Response:
    """PUT production of maniac to ``version``, as an admin."""
    return httpx.put(
        f"{server.url}/v1/models/maniac/aliases/production",
        json={"version": version},
        headers=ADMIN,
        timeout=30,
    )


def test_moving_an_alias_over_a_garbage_s3_aliases_json_answers_409_not_500(
    trained_store: Path, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    backend = _backend("s3", tmp_path, request)
    store = _store(backend, trained_store, ("maniac",), versions=2)
    backend.put(store, "maniac/aliases.json", GARBAGE)
    server = Server(store.url, models="maniac")
    try:
        put = _promote(server, 2)
        assert put.status_code == 409, put.text
        detail = error_of(put)
        assert detail["code"] == "integrity_error", detail
        assert "aliases.json is not a valid alias object" in detail["message"], detail
        assert _model(server)["serving"] == 1  # the alias did not move
    finally:
        server.stop()


def test_one_model_failing_unexpectedly_does_not_stop_the_refresh_of_the_others(
    trained_store: Path, tmp_path: Path
) -> None:
    """maniac's aliases.json a folder: reading it raises IsADirectoryError, no StoreError,
    which stopped the whole refresh at maniac, msrc9 unread and /readyz 503 for good."""
    store = copy_store(trained_store, tmp_path / "store")
    (store / "maniac" / "aliases.json").unlink()
    (store / "maniac" / "aliases.json").mkdir()
    server = Server(store, wait=False)
    try:
        server.wait_ready(60)
        ready = httpx.get(f"{server.url}/readyz", timeout=10).json()
        assert ready["models"] == {"maniac": None, "msrc9": 1}, ready
        assert ready["unready"] == {
            "maniac": "maniac (store: IsADirectoryError; details in the server log)"
        }, ready
        server.wait_for_log(
            lambda line: (
                line.get("level") == "error" and "cannot refresh maniac" in line.get("message", "")
            ),
            10,
        )
    finally:
        server.stop()
