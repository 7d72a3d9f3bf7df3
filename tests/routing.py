"""What the routing tests of haproxy and nginx share: a real demo, and clients under load.

``Load`` runs ``CLIENTS`` threads posting a MANIAC demo through a proxy until
stopped, each with its own ``X-Sequence-Id`` when ``pinned`` (so each sticks
to one replica); every answer's status and version is recorded, and a
transport error counts as a failed request.
"""

from __future__ import annotations

import json
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.service_fixtures import REPO, gnet

CLIENTS = 16
KEY = "replicas-share-this-sequence-key"  # GNET_SEQUENCE_KEY: tokens resume anywhere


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


class Load:
    """``CLIENTS`` threads posting the demo through haproxy until stopped (at most 120 s)."""

    def __init__(
        self, url: str, body: dict[str, Any], pinned: bool, api_key: str | None = None
    ) -> None:
        self.url, self.body, self.pinned = f"{url}/v1/models/maniac/predict", body, pinned
        self.api_key = api_key
        self.stop_event = threading.Event()
        self.results: list[list[tuple[int, int | None]]] = [[] for _ in range(CLIENTS)]
        self.errors: list[str] = []
        self.threads = [threading.Thread(target=self._run, args=(i,)) for i in range(CLIENTS)]

    def _run(self, i: int) -> None:
        headers = {"X-Sequence-Id": f"client-{i}"} if self.pinned else {}
        if self.api_key:
            headers["X-API-Key"] = self.api_key
        deadline = time.monotonic() + 120
        with httpx.Client(timeout=60) as http:
            while not self.stop_event.is_set() and time.monotonic() < deadline:
                try:
                    response = http.post(self.url, json=self.body, headers=headers)
                except httpx.TransportError as error:
                    self.errors.append(repr(error))
                    self.results[i].append((0, None))
                    continue
                if response.status_code != 200:
                    self.errors.append(f"{response.status_code}: {response.text[:300]}")
                version = response.json().get("version") if response.status_code == 200 else None
                self.results[i].append((response.status_code, version))

    def __enter__(self) -> Load:
        for thread in self.threads:
            thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_event.set()
        for thread in self.threads:
            thread.join(timeout=90)

    def failures(self) -> list[tuple[int, int | None]]:
        return [r for client in self.results for r in client if r[0] != 200]

    def count(self) -> int:
        return sum(len(client) for client in self.results)
