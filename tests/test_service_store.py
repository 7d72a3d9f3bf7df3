"""The service over the S3 store, in process: the verified cache, and what it says when a
version is refused or the store does not exist (the defect found on the folder store).

The multi-process behaviour (replicas, haproxy, the object store stopped) is
in ``test_replicas.py``.
"""

from __future__ import annotations

import asyncio
import uuid
from pathlib import Path
from typing import Any

import pytest

from gnet_testing.seaweedfs import BUCKET, SeaweedFS
from model_store import ModelStore, copy_version
from model_store._s3_objects import Objects, make_client
from model_store._s3_store import S3Store
from service.settings import Settings
from tests.routing import demo
from tests.service_fixtures import copy_store, in_process_client, trained_store
from tests.store_backends import flipped, version_key

__all__ = ["demo", "trained_store"]


@pytest.fixture
def bucket_store(trained_store: Path, seaweedfs: SeaweedFS) -> S3Store:
    store = S3Store(Objects(make_client(), BUCKET, f"svc-{uuid.uuid4().hex[:8]}/"))
    trained = ModelStore(trained_store)
    for _ in range(2):
        copy_version(trained, store, "maniac", trained.version_of("maniac", "production"))
    return store


async def _get(
    settings: Settings, *paths: str, body: dict[str, Any] | None = None
) -> list[tuple[int, dict[str, Any]]]:
    """GET each path (POST ``body`` to a path ending in /predict)."""
    async with in_process_client(settings) as client:
        answers = []
        for path in paths:
            if path.split("?")[0].endswith("/predict"):
                response = await client.post(path, json=body)
            else:
                response = await client.get(path)
            answers.append((response.status_code, response.json()))
        return answers


def test_cache_holds_exactly_the_verified_version(bucket_store: S3Store, tmp_path: Path) -> None:
    settings = Settings(store=bucket_store.url, cache_dir=tmp_path / "cache", models=["maniac"])
    ((status, ready),) = asyncio.run(_get(settings, "/readyz"))
    assert (status, ready["models"], ready["store"]) == (200, {"maniac": 2}, "ok")
    cached = ModelStore(tmp_path / "cache")
    assert cached.versions("maniac") == [2]  # latest, downloaded, renamed in
    assert cached.verify("maniac", 2).ok
    remote = bucket_store.load("maniac", 2).manifest
    assert cached.manifest("maniac", 2).files == remote.files
    assert not list((tmp_path / "cache" / ".staging").iterdir())


def test_a_refused_version_is_named_in_readyz_and_every_503(
    bucket_store: S3Store, tmp_path: Path, demo: dict[str, Any], caplog: pytest.LogCaptureFixture
) -> None:
    """Named with the kind of failure; its text (paths, bucket keys) only in the log."""
    key = version_key("maniac", 2, "model.onnx")
    data = bucket_store.objects.get(key)
    assert data is not None
    bucket_store.objects.put(key, flipped(data.data))  # rotted in the bucket
    settings = Settings(store=bucket_store.url, cache_dir=tmp_path / "cache", models=["maniac"])
    (status, ready), (predict_status, answer), (named_status, named) = asyncio.run(
        _get(
            settings,
            "/readyz",
            "/v1/models/maniac/predict",
            "/v1/models/maniac/predict?version=2",
            body=demo,
        )
    )
    # No alias: the last good version serves (issue 27); the refused one answers 503.
    assert (status, predict_status, named_status) == (200, 200, 503)
    assert ready["models"] == {"maniac": 1} and answer["version"] == 1
    message = error_of_body(named)
    assert "maniac:2 cannot be served (ChecksumMismatchError; details in the server log)" in (
        message
    )
    assert "model.onnx" not in message, message
    logged = [r.getMessage() for r in caplog.records if r.name == "gnet.registry"]
    assert any("refusing maniac:2" in m and "model.onnx" in m for m in logged), logged
    assert not (tmp_path / "cache" / "maniac" / "versions" / "2").exists()  # never cached


def error_of_body(body: dict[str, Any]) -> str:
    message: str = body["detail"]["message"]
    return message


@pytest.mark.parametrize("kind", ["folder", "bucket"])
def test_a_missing_store_is_said_in_readyz(
    kind: str, tmp_path: Path, seaweedfs: SeaweedFS, caplog: pytest.LogCaptureFixture
) -> None:
    url = str(tmp_path / "nowhere") if kind == "folder" else "s3://no-such-bucket-gnet/x"
    ((status, ready),) = asyncio.run(_get(Settings(store=url), "/readyz"))
    assert status == 503
    assert f"store {url} does not exist" in error_of_body(ready)
    assert any(
        "does not exist" in r.getMessage() and r.levelname == "WARNING" for r in caplog.records
    )


def test_the_cache_bound_spares_a_live_sequence_s_version(
    trained_store: Path, tmp_path: Path, demo: dict[str, Any]
) -> None:
    """GNET_CACHE_MAX_MB below one version: every copy-in evicts what nothing pins. A live
    sequence pins its version (the service hands the cache its pins); once it ends, its
    version goes at the next copy-in."""
    store = ModelStore(copy_store(trained_store, tmp_path / "store"))
    for _ in range(3):  # maniac 2, 3, 4: the same files; production stays 1
        copy_version(store, store, "maniac", 1)
    cache = tmp_path / "cache"
    settings = Settings(
        store=str(store.root), cache_dir=cache, cache_max_mb=0.001, models=["maniac"]
    )
    keyframes = {"keyframes": demo["keyframes"][:2], "start": True}

    async def scenario() -> list[list[int]]:
        held = []
        async with in_process_client(settings) as client:
            sequence = "/v1/models/maniac/sequences/pinning"
            started = await client.post(f"{sequence}?version=2", json=keyframes)
            assert started.status_code == 200 and started.json()["version"] == 2, started.text
            predict = "/v1/models/maniac/predict"
            assert (await client.post(f"{predict}?version=3", json=demo)).status_code == 200
            held.append(ModelStore(cache).versions("maniac"))
            assert (await client.delete(sequence)).status_code == 200
            assert (await client.post(f"{predict}?version=4", json=demo)).status_code == 200
            held.append(ModelStore(cache).versions("maniac"))
        return held

    while_live, after_end = asyncio.run(scenario())
    assert while_live == [1, 2, 3]  # 1: production and served; 2: the live sequence's
    assert after_end == [1, 4]  # 2 and 3 pinned by nothing any more; 4 just loaded (latest)


def test_a_read_only_identity_serves_and_an_alias_put_is_a_503(
    bucket_store: S3Store,
    seaweedfs: SeaweedFS,
    demo: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """deploy/seaweedfs/s3.json's serving identity (Read, List; what deploy/k8s uses): the
    service loads and serves; an alias PUT cannot write and says so (503), never a 500."""
    from tests.service_fixtures import TOKEN

    for key, value in seaweedfs.env(read_only=True).items():
        monkeypatch.setenv(key, value)
    settings = Settings(store=bucket_store.url, models=["maniac"], admin_token=TOKEN)

    async def main() -> list[Any]:
        async with in_process_client(settings) as client:
            ready = await client.get("/readyz")
            answer = await client.post("/v1/models/maniac/predict", json=demo)
            put = await client.put(
                "/v1/models/maniac/aliases/staging",
                json={"version": 1},
                headers={"Authorization": f"Bearer {TOKEN}"},
            )
            return [ready, answer, put]

    ready, answer, put = asyncio.run(main())
    assert ready.status_code == 200 and answer.status_code == 200, (ready.text, answer.text)
    assert put.status_code == 503, put.text
    assert put.json()["detail"]["code"] == "store_unwritable"
    assert "staging" not in bucket_store.aliases("maniac")
