"""The verified cache inside the store (``open_store(url, cache_dir=…)``) and ``copy_version``.

Both run on both backends as the source (a folder, and a bucket of the
session's SeaweedFS). The cache's offline behaviour is driven by a source
that raises ``StoreUnavailableError`` on demand (the real outage, SeaweedFS
stopped under running replicas, is in ``test_replicas.py``).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import pytest

from model_store import (
    PRODUCTION,
    CachingStore,
    ChecksumMismatchError,
    ModelStore,
    Store,
    StoreUnavailableError,
    copy_version,
    open_store,
)
from tests.store_backends import Backend, S3Backend, version_key
from tests.test_model_store import PAYLOAD, backend, flip, make_payload, publish

__all__ = ["backend"]
VERSION_BYTES = sum(PAYLOAD.values()) + len('{"seed": 0, "accuracy": 0.81}')


@pytest.fixture
def source(backend: Backend) -> Store:
    return backend.new("source")


def published(store: Store, tmp_path: Path, count: int) -> list[int]:
    versions = []
    for seed in range(count):
        payload = make_payload(tmp_path / f"run-{seed}", seed=seed)
        versions.append(publish(store, payload).version)
    return versions


def held(cache: Path) -> list[int]:
    local = ModelStore(cache)
    return local.versions("maniac") if "maniac" in local.models() else []


def staging_left(cache: Path) -> list[str]:
    staging = cache / ".staging"
    return sorted(p.name for p in staging.iterdir()) if staging.exists() else []


def test_open_store_with_a_cache_copies_verifies_and_loads_from_it(
    source: Store, tmp_path: Path
) -> None:
    published(source, tmp_path, 2)
    cache_dir = tmp_path / "cache"
    store = open_store(source.url, cache_dir=cache_dir)
    assert isinstance(store, CachingStore) and store.offline is None
    assert held(cache_dir) == []
    found = store.load("maniac")  # no production: latest
    assert found.version == 2 and found.path == cache_dir.absolute() / "maniac" / "versions" / "2"
    assert held(cache_dir) == [2]
    assert ModelStore(cache_dir).verify("maniac", 2).ok
    assert ModelStore(cache_dir).manifest("maniac", 2) == source.manifest("maniac", 2)
    for relative in found.manifest.files:
        assert store.read_bytes(found, relative) == source.read_bytes(found, relative)
    assert staging_left(cache_dir) == []
    assert source.offline is None  # the plain backends say so through the same protocol


def test_a_damaged_source_version_never_enters_the_cache(
    backend: Backend, source: Store, tmp_path: Path
) -> None:
    published(source, tmp_path, 1)
    flip(backend, source, version_key("maniac", 1, "model.onnx"))
    cache_dir = tmp_path / "cache"
    store = open_store(source.url, cache_dir=cache_dir)
    with pytest.raises(ChecksumMismatchError, match=r"maniac:1: model\.onnx"):
        store.load("maniac", 1)
    assert held(cache_dir) == [] and staging_left(cache_dir) == []


def test_eviction_is_lru_and_spares_aliases_latest_and_pins(
    source: Store, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    published(source, tmp_path, 5)
    source.promote("maniac", 1)
    pins: set[tuple[str, int]] = set()
    cache_dir = tmp_path / "cache"
    # room for two and a half versions: a third one always forces an eviction
    store = open_store(
        source.url, cache_dir=cache_dir, cache_max_mb=2.5 * VERSION_BYTES / 1e6, pinned=lambda: pins
    )
    # what a poll reads: remembered in the cache, where the pins are read from
    assert store.versions("maniac") == [1, 2, 3, 4, 5]
    assert store.aliases("maniac") == {PRODUCTION: 1}
    for version in (1, 2, 3):
        store.load("maniac", version)
    assert held(cache_dir) == [1, 3]  # 2 was the oldest that no alias names
    store.load("maniac", 2)
    assert held(cache_dir) == [1, 2]  # 3 was now the least recently used
    pins.add(("maniac", 2))  # a live sequence runs on 2
    with caplog.at_level(logging.WARNING, logger="gnet.cache"):
        store.load("maniac", 3)
    assert held(cache_dir) == [1, 2, 3]  # nothing may go: over its bound, and it says so
    assert any("every version left is pinned" in r.getMessage() for r in caplog.records)
    pins.clear()
    store.load("maniac", 5)  # latest: kept, like an alias's version
    assert held(cache_dir) == [1, 5]
    assert staging_left(cache_dir) == []


class Flaky:
    """A store that answers until ``down`` is set, then raises as an unreachable server."""

    def __init__(self, store: Store) -> None:
        self.store, self.down = store, False

    def __getattr__(self, name: str) -> Any:
        attribute = getattr(self.store, name)
        if not callable(attribute):
            return attribute

        def call(*args: Any, **kwargs: Any) -> Any:
            if self.down:
                raise StoreUnavailableError(f"{self.store.url}: connection refused")
            return attribute(*args, **kwargs)

        return call


def test_with_the_source_down_the_cache_answers_and_says_why(source: Store, tmp_path: Path) -> None:
    published(source, tmp_path, 2)
    source.promote("maniac", 1)
    flaky = Flaky(source)
    store = CachingStore(flaky, tmp_path / "cache")
    assert store.versions("maniac") == [1, 2] and store.aliases("maniac") == {PRODUCTION: 1}
    assert store.load("maniac").version == 1  # production, cached
    flaky.down = True
    assert store.versions("maniac") == [1]  # what is cached of what was last known
    assert store.aliases("maniac") == {PRODUCTION: 1}
    # the kind only: the text (an endpoint, a bucket) goes to the log, never to /readyz
    assert store.offline is not None and "connection refused" not in store.offline
    assert store.offline.endswith("details in the server log")
    assert store.load("maniac").version == 1  # from the cache alone
    with pytest.raises(StoreUnavailableError):
        store.load("maniac", 2)  # never cached: cannot be had now
    # a second process starts from the same folder while the source is down
    newcomer = CachingStore(flaky, tmp_path / "cache")
    assert newcomer.aliases("maniac") == {PRODUCTION: 1} and newcomer.load("maniac").version == 1
    flaky.down = False
    assert store.versions("maniac") == [1, 2] and store.offline is None


@pytest.mark.parametrize("into", ["same", "folder", "s3"])
def test_copy_version_publishes_the_same_files_as_the_next_version(
    request: pytest.FixtureRequest, source: Store, tmp_path: Path, into: str
) -> None:
    published(source, tmp_path, 2)
    destination: Store
    if into == "same":
        destination = source
    elif into == "folder":
        destination = ModelStore(tmp_path / "destination")
    else:
        request.getfixturevalue("seaweedfs")
        destination = S3Backend().new("destination")
    copied = copy_version(source, destination, "maniac", 1)
    original = source.manifest("maniac", 1)
    assert copied.version == (3 if into == "same" else 1)
    assert copied.files == original.files
    kept = {"version", "created_at"}
    assert copied.model_dump(exclude=kept) == original.model_dump(exclude=kept)
    assert destination.verify("maniac", copied.version).ok


def test_copy_version_refuses_a_damaged_source_and_publishes_nothing(
    backend: Backend, source: Store, tmp_path: Path
) -> None:
    published(source, tmp_path, 1)
    flip(backend, source, version_key("maniac", 1, "encoder.onnx"))
    destination = ModelStore(tmp_path / "destination")
    with pytest.raises(ChecksumMismatchError, match=r"encoder\.onnx"):
        copy_version(source, destination, "maniac", 1)
    assert destination.models() == []
