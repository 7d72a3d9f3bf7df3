"""One fixture per store backend, and the raw access tests use to damage a store.

Tests never flip bytes in a folder directly: they ask the backend to read,
write or delete one *object* by its key (``maniac/versions/1/model.onnx``,
the same key layout in both backends) — a file for the folder store, an
S3 object for the S3 store — so every integrity test runs on both.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from gnet_testing.seaweedfs import BUCKET
from model_store import ModelStore, Store
from model_store._s3_objects import Objects, make_client
from model_store._s3_publish import claimed
from model_store._s3_store import S3Store
from model_store._staging import STAGING


def version_key(name: str, version: int, rel: str) -> str:
    return f"{name}/versions/{version}/{rel}"


def flipped(data: bytes) -> bytes:
    """One byte changed (an empty file gains one)."""
    if not data:
        return b"x"
    changed = bytearray(data)
    changed[len(changed) // 2] ^= 0xFF
    return bytes(changed)


class FolderBackend:
    kind = "folder"

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp

    def new(self, label: str = "store") -> ModelStore:
        return ModelStore(self.tmp / label)

    def url(self, store: Store) -> str:
        return store.url

    def _root(self, store: Store) -> Path:
        assert isinstance(store, ModelStore)
        return store.root

    def get(self, store: Store, key: str) -> bytes | None:
        path = self._root(store) / key
        return path.read_bytes() if path.is_file() else None

    def put(self, store: Store, key: str, data: bytes) -> None:
        path = self._root(store) / key
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)

    def delete(self, store: Store, key: str) -> None:
        (self._root(store) / key).unlink()

    def keys(self, store: Store) -> list[str]:
        root = self._root(store)
        if not root.exists():
            return []
        return sorted(
            p.relative_to(root).as_posix()
            for p in root.rglob("*")
            if not p.is_dir() and p.name != ".lock"
        )

    def leftovers(self, store: Store) -> list[str]:
        staging = self._root(store) / STAGING
        return sorted(p.name for p in staging.iterdir()) if staging.exists() else []


class S3Backend:
    kind = "s3"

    def __init__(self) -> None:
        self.client = make_client()

    def new(self, label: str = "store") -> S3Store:
        return S3Store(Objects(self.client, BUCKET, f"{label}-{uuid.uuid4().hex[:12]}/"))

    def url(self, store: Store) -> str:
        return store.url

    def _objects(self, store: Store) -> Objects:
        assert isinstance(store, S3Store)
        return store.objects

    def get(self, store: Store, key: str) -> bytes | None:
        found = self._objects(store).get(key)
        return found.data if found else None

    def put(self, store: Store, key: str, data: bytes) -> None:
        self._objects(store).put(key, data)

    def delete(self, store: Store, key: str) -> None:
        self._objects(store).delete(key)

    def keys(self, store: Store) -> list[str]:
        return sorted(self._objects(store).list(""))

    def leftovers(self, store: Store) -> list[str]:
        """Claims whose uploads are there without a manifest: what gc should remove."""
        objects = self._objects(store)
        found = []
        for name in {k.split("/")[0] for k in objects.list("")}:
            for version in claimed(objects, name):
                keys = objects.list(f"{name}/versions/{version}/")
                if keys and "manifest.json" not in keys:
                    found.append(f"{name}/{version}")
        return sorted(found)


Backend = FolderBackend | S3Backend
