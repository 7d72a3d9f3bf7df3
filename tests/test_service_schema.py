"""Schemathesis over the service's OpenAPI schema, against the live server.

Every operation gets generated requests (valid and invalid, a bounded number
of examples each): none may answer 5xx, and every answer must conform to the
schema — status codes, content types, bodies (errors included). The schema
is the app's own (built in-process, no model needed), and the first test
checks that the live server publishes exactly it. (``from_fixture``, the lazy
loader, does not work with pytest 9 in schemathesis 4.32.)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
import schemathesis
from hypothesis import HealthCheck, settings

from service.app import create_app
from service.settings import Settings
from tests.service_fixtures import Server, server, trained_store

__all__ = ["server", "trained_store"]

OPENAPI = create_app(Settings(store=Path("unused"))).openapi()
schema = schemathesis.openapi.from_dict(OPENAPI)


def test_live_server_publishes_this_schema(server: Server) -> None:
    assert httpx.get(f"{server.url}/openapi.json").json() == OPENAPI
    paths = set(OPENAPI["paths"])
    assert {"/v1/models/{name}/predict", "/v2/models/{name}/versions/{version}/infer"} <= paths
    assert {"/v1/models/{name}/history", "/demo/examples", "/demo/examples/{name}"} <= paths
    assert "/demo/images/{demo}/{keyframe_id}.png" in paths
    assert "/v1/models/{name}/sequences/{sequence_id}" in paths
    assert len(paths) == 23


@schema.parametrize()
@settings(
    max_examples=30,
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_api_conforms_to_its_schema(case: Any, server: Server) -> None:
    case.call_and_validate(base_url=server.url)
