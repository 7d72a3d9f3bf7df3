"""The benchmark echo route: mounted only by GNET_BENCH_ECHO, same body validation as
/predict, never in the OpenAPI schema."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import httpx
import pytest

from service.settings import Settings
from tests.service_fixtures import error_of, in_process_client, trained_store

__all__ = ["trained_store"]

BODY = {
    "keyframes": [
        {
            "nodes": [{"id": 1, "label": "Hand"}, {"id": 2, "label": "Knife"}],
            "edges": [{"source": 1, "target": 2, "relation": "touching"}],
        }
    ]
    * 3
}
DUPLICATE_IDS = {"keyframes": [{"nodes": [{"id": 1, "label": "Hand"}, {"id": 1, "label": "Box"}]}]}


def _run(settings: Settings, check: Callable[[httpx.AsyncClient], Awaitable[None]]) -> None:
    async def main() -> None:
        async with in_process_client(settings) as client:
            await check(client)

    asyncio.run(main())


def test_echo_is_404_unless_enabled(trained_store: Path) -> None:
    async def check(client: httpx.AsyncClient) -> None:
        response = await client.post("/v1/models/maniac/echo", json=BODY)
        assert response.status_code == 404
        assert error_of(response)["code"] == "not_found"
        assert (await client.post("/v1/models/maniac/predict", json=BODY)).status_code == 200

    _run(Settings(store=trained_store, reload_interval_s=0.05), check)
    assert Settings().bench_echo is False


def test_echo_validates_like_predict_and_runs_no_model(
    trained_store: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_model(*args: object, **kwargs: object) -> None:
        raise AssertionError("the echo route ran the model")

    async def check(client: httpx.AsyncClient) -> None:
        response = await client.post("/v1/models/maniac/echo", json=BODY)
        assert response.status_code == 200
        assert response.json() == {"model": "maniac", "version": 1, "keyframes": 3}
        invalid: list[dict[str, Any]] = [
            DUPLICATE_IDS,
            {"keyframes": []},
            {"keyframes": [{}], "extra": 1},
        ]
        for body in invalid:
            echoed = await client.post("/v1/models/maniac/echo", json=body)
            predicted = await client.post("/v1/models/maniac/predict", json=body)
            assert echoed.status_code == predicted.status_code == 422
            assert error_of(echoed)["field"] == error_of(predicted)["field"]
        too_many = {"keyframes": BODY["keyframes"] * 2}  # 6 keyframes > max_keyframes=5
        assert error_of(await client.post("/v1/models/maniac/echo", json=too_many))["code"] == (
            "limit_exceeded"
        )
        missing = await client.post("/v1/models/nope/echo", json=BODY)
        assert missing.status_code == 404
        paths = (await client.get("/openapi.json")).json()["paths"]
        assert not any(path.endswith("/echo") for path in paths)

    settings = Settings(
        store=trained_store, reload_interval_s=0.05, bench_echo=True, max_keyframes=5
    )

    async def checked(client: httpx.AsyncClient) -> None:
        # Patched once the model is loaded and warm, so only requests can hit it.
        from service.runtime import LoadedModel

        for method in ("run", "predict_windows", "predict_sequences"):
            monkeypatch.setattr(LoadedModel, method, no_model)
        await check(client)

    _run(settings, checked)
