"""The service stands alone: no torch or training code, settings from the environment,
admin off without a token, readiness that waits for models.

The torch check runs the app in a fresh interpreter (this test process has
torch loaded by the other tests), drives it through httpx's ASGI transport
with its lifespan, then reports what ``sys.modules`` holds.
"""

from __future__ import annotations

import ast
import asyncio
import json
import subprocess
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError

from model_store import ModelStore, copy_version
from service.app import create_app
from service.settings import Settings
from tests.service_fixtures import REPO, copy_store, error_of, gnet, trained_store

__all__ = ["trained_store"]

FORBIDDEN = ("torch", "torch_geometric", "training", "pickle", "joblib", "dill", "cloudpickle")

SCRIPT = r"""
import asyncio, json, sys
import httpx
from service.app import create_app
from service.settings import Settings

async def main():
    app = create_app(Settings(store=sys.argv[1], reload_interval_s=0.05))
    body = {"keyframes": [{"nodes": [{"id": 1, "label": "Hand"}, {"id": 2, "label": "Knife"}],
                           "edges": [{"source": 1, "target": 2, "relation": "touching"}]}]}
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://gnet") as client:
            for _ in range(200):
                if (await client.get("/readyz")).status_code == 200:
                    break
                await asyncio.sleep(0.05)
            metadata = (await client.get("/v2/models/maniac")).json()
            features = next(i for i in metadata["inputs"] if i["name"] == "x")["shape"][1]
            tensors = {"inputs": [
                {"name": "x", "datatype": "FP32", "shape": [1, features],
                 "data": [1.0] + [0.0] * (features - 1)},
                {"name": "edge_index", "datatype": "INT64", "shape": [2, 0], "data": []},
                {"name": "edge_type", "datatype": "INT64", "shape": [0], "data": []},
                {"name": "graph_sizes", "datatype": "INT64", "shape": [1], "data": [1]},
            ]}
            statuses = [
                (await client.get("/readyz")).status_code,
                (await client.post("/v1/models/maniac/predict", json=body)).status_code,
                (await client.post("/v1/models/maniac/predict/batch",
                                   json={"instances": [body, body]})).status_code,
                (await client.post("/v1/models/maniac/embed", json=body)).status_code,
                (await client.post("/v2/models/maniac/infer", json=tensors)).status_code,
                (await client.get("/v1/models")).status_code,
            ]
    roots = {"torch", "torch_geometric", "training"}
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in roots)
    print(json.dumps({"statuses": statuses, "loaded": loaded, "torch": "torch" in sys.modules}))

asyncio.run(main())
"""


def test_serving_never_imports_torch(trained_store: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(trained_store)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["statuses"] == [200] * 6
    assert report["torch"] is False and report["loaded"] == [], report["loaded"]


def test_service_source_imports_nothing_forbidden() -> None:
    """A static look at every module of the package (lazy imports included)."""
    offenders = []
    for path in sorted((REPO / "service").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in FORBIDDEN]
            # the store's internals stay inside it: the service uses its public API only
            offenders += [f"{path.name}: {n}" for n in names if n.startswith("model_store._")]
    assert offenders == []


def test_settings_come_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("GNET_STORE", "/srv/models")
    monkeypatch.setenv("GNET_MODELS", "maniac, msrc9,")
    monkeypatch.setenv("GNET_ADMIN_TOKEN", "  ")
    monkeypatch.setenv("GNET_MAX_BODY_BYTES", "2048")
    monkeypatch.setenv("GNET_RELOAD_INTERVAL_S", "0.5")
    settings = Settings()
    assert str(settings.store) == "/srv/models" and settings.models == ["maniac", "msrc9"]
    assert settings.admin_token is None and settings.max_body_bytes == 2048
    assert (settings.host, settings.port, settings.reload_interval_s) == ("127.0.0.1", 8000, 0.5)
    monkeypatch.setenv("GNET_MODELS", "../etc")
    with pytest.raises(ValidationError):
        Settings()
    monkeypatch.setenv("GNET_MODELS", "")
    monkeypatch.setenv("GNET_PORT", "http")
    refused = subprocess.run(gnet("serve"), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "port" in refused.stderr


async def _in_process(
    settings: Settings, check: Callable[[httpx.AsyncClient], Awaitable[None]]
) -> None:
    """Run ``check`` against an app driven through httpx's ASGI transport, lifespan included."""
    app = create_app(settings)
    async with app.router.lifespan_context(app):
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://gnet") as client:
            await check(client)


async def _until(
    client: httpx.AsyncClient, path: str, predicate: Callable[[httpx.Response], bool]
) -> None:
    for _ in range(200):
        if predicate(await client.get(path)):
            return
        await asyncio.sleep(0.05)
    raise AssertionError(f"{path} never answered as expected")


def test_admin_is_forbidden_without_a_configured_token(trained_store: Path) -> None:
    async def check(client: httpx.AsyncClient) -> None:
        for headers in ({}, {"Authorization": "Bearer anything"}):
            response = await client.put(
                "/v1/models/maniac/aliases/production", json={"version": 1}, headers=headers
            )
            assert response.status_code == 403
            assert error_of(response)["code"] == "admin_disabled"

    asyncio.run(_in_process(Settings(store=trained_store, admin_token=None), check))


def test_not_ready_until_a_model_is_loaded(tmp_path: Path, trained_store: Path) -> None:
    async def empty(client: httpx.AsyncClient) -> None:
        await _until(client, "/v1/models", lambda r: r.status_code == 200)
        assert (await client.get("/healthz")).status_code == 200
        response = await client.get("/readyz")
        assert response.status_code == 503 and error_of(response)["code"] == "not_ready"
        assert (await client.get("/v2/health/ready")).status_code == 503
        assert (await client.get("/v1/models")).json() == {"models": []}

    asyncio.run(_in_process(Settings(store=tmp_path / "empty", reload_interval_s=0.05), empty))

    # A store whose only version is corrupted: alive, never ready, the failure counted.
    store = ModelStore(copy_store(trained_store, tmp_path / "store"))
    bad = copy_version(store, store, "maniac", 1).version
    store.promote("maniac", bad)
    store.delete("maniac", 1)
    (store.root / "maniac" / "versions" / str(bad) / "encoder.onnx").write_bytes(b"garbage")

    async def corrupted(client: httpx.AsyncClient) -> None:
        await _until(client, "/metrics", lambda r: 'outcome="failed"' in r.text)
        assert (await client.get("/healthz")).status_code == 200
        assert (await client.get("/readyz")).status_code == 503
        assert (await client.get("/v1/models/maniac")).json()["serving"] is None
        body: dict[str, Any] = {"keyframes": [{"nodes": []}]}
        unavailable = await client.post("/v1/models/maniac/predict", json=body)
        assert unavailable.status_code == 503 and unavailable.headers["retry-after"] == "1"
        assert error_of(unavailable)["code"] == "model_unavailable"

    settings = Settings(store=store.root, models=["maniac"], reload_interval_s=0.05)
    asyncio.run(_in_process(settings, corrupted))


# -- the layering of issue 18: one transport-neutral data plane, thin transports ---------

HTTP_LAYER = {
    "app",
    "http_entry",
    "http_direct",
    "bodies",
    "connection_guard",
    "whole_answers",
    "deps",
    "errors",
    "middleware",
    "openapi",
}  # + routes/
WEB_FRAMEWORKS = ("fastapi", "starlette", "uvicorn", "grpc", "websockets")


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports (absolute imports, lazy ones included)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}
    return found


def _module(path: Path) -> str:
    return ".".join(path.relative_to(REPO).with_suffix("").parts)


def _shared_modules() -> list[Path]:
    """The modules no transport owns: everything but the HTTP layer and service/grpc/."""
    paths = []
    for path in sorted((REPO / "service").rglob("*.py")):
        parts = path.relative_to(REPO / "service").parts
        if parts[0] in ("routes", "grpc") or path.stem in HTTP_LAYER or path.stem == "cli":
            continue
        paths.append(path)
    return paths


def test_shared_modules_import_no_web_framework_and_no_http_layer() -> None:
    """The data plane, the engine, the registry … raise domain errors only
    (service/failures.py) and know nothing of HTTP or gRPC."""
    offenders = []
    for path in _shared_modules():
        for name in _imports(path):
            root = name.split(".")[0]
            http = name.startswith("service.") and (
                name.split(".")[1] in HTTP_LAYER or name.startswith("service.routes")
            )
            if root in WEB_FRAMEWORKS or http or name.startswith("service.grpc"):
                offenders.append(f"{_module(path)} imports {name}")
    assert offenders == []
    assert any(p.parts[-2] == "dataplane" for p in _shared_modules())  # the test sees them


def test_grpc_imports_nothing_of_the_http_layer() -> None:
    offenders = []
    for path in sorted((REPO / "service" / "grpc").glob("*.py")):
        for name in _imports(path):
            parts = name.split(".")
            if parts[0] in ("fastapi", "starlette") or (
                parts[0] == "service" and len(parts) > 1 and (
                    parts[1] in HTTP_LAYER or parts[1] == "routes"
                )
            ):  # fmt: skip
                offenders.append(f"{_module(path)} imports {name}")
    assert offenders == []


def test_no_router_imports_another_router() -> None:
    offenders = []
    for path in sorted((REPO / "service" / "routes").glob("*.py")):
        for name in _imports(path):
            if name.startswith("service.routes.") and name != _module(path):
                offenders.append(f"{_module(path)} imports {name}")
    assert offenders == []


def test_each_transport_has_exactly_one_error_table() -> None:
    """HTTP maps the domain errors in service/errors.py, gRPC in service/grpc/convert.py
    (the WebSocket sends HTTP's error body); no HTTP-to-gRPC table is left."""
    tables = []
    for path in sorted((REPO / "service").rglob("*.py")):
        text = path.read_text()
        assert "HTTP_TO_STATUS" not in text, path
        tables += [_module(path)] * text.count("dict[type[ServiceError],")
    assert sorted(tables) == ["service.errors", "service.grpc.convert"]


def test_unknown_versions_list_the_store_at_most_once_per_poll_interval(
    trained_store: Path,
) -> None:
    """``?version=999`` asked 20 times within one poll interval: one listing of the store
    (on S3 a LIST each), not 20; every answer still a 404 naming the versions."""
    listings: list[str] = []

    async def main() -> None:
        app = create_app(Settings(store=trained_store, reload_interval_s=600))
        async with app.router.lifespan_context(app):
            store = app.state.gnet.store
            real = store.versions

            def counted(name: str) -> list[int]:
                listings.append(name)
                return list(real(name))

            transport = httpx.ASGITransport(app=app)
            async with httpx.AsyncClient(transport=transport, base_url="http://gnet") as client:
                await _until(client, "/readyz", lambda r: r.status_code == 200)
                store.versions = counted  # after the watcher's first tick
                for version in range(990, 1010):
                    response = await client.get(
                        "/v1/models/maniac", params={"version": version}
                    )  # a route that ignores ?version=: the registry is asked below
                    body = {"keyframes": [{"nodes": [{"id": 1, "label": "Hand"}]}]}
                    answer = await client.post(
                        "/v1/models/maniac/predict", params={"version": version}, json=body
                    )
                    assert response.status_code == 200
                    assert answer.status_code == 404, answer.text
                    assert error_of(answer)["code"] == "version_not_found"

    asyncio.run(main())
    assert listings == ["maniac"], listings
