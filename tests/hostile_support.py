"""What the hostile-client tests share: the keys of their callers, the dense keyframes an
attacker sends, the server's RSS, and :func:`beside` — a prober of ``/healthz`` and a
well-behaved client that run next to each attack and check what they saw afterwards."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from tests.service_fixtures import Server

ATTACKER = "attacker-key-0123456789abcdef"
NEIGHBOUR = "neighbour-key-0123456789abcdef"
OTHER = "other-client-key-0123456789abcdef"
RSS_BOUND_MB = 900  # the Kubernetes memory limit is 1 GiB (deploy/k8s/deployment.yaml)
HEALTH_BOUND_S = 1.0


def write_keys(path: Path) -> Path:
    """Three callers: an attacker with small quotas, and two well-behaved ones."""
    clients = [
        {
            "client": "attacker",
            "key": ATTACKER,
            "max_sequences": 20,
            "starts_per_s": 200,
            "max_websockets": 3,
            "sequence_memory_mb": 4,
        },
        {"client": "neighbour", "key": NEIGHBOUR},
        {"client": "other", "key": OTHER},
    ]
    path.write_text(json.dumps({"clients": clients}))
    return path


def rss_mb(server: Server) -> float:
    for line in Path(f"/proc/{server.proc.pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def dense_keyframe(real: dict[str, Any], nodes: int, edges: int) -> dict[str, Any]:
    """``nodes`` copies of a real keyframe's nodes (new ids, same labels and positions) and
    ``edges`` distinct ``touching`` edges between them (no null relation: nothing compacts)."""
    source = real["nodes"]
    made = [{**source[i % len(source)], "id": 1000 + i} for i in range(nodes)]
    pairs = [(a, b) for a in range(nodes) for b in range(nodes) if a != b][:edges]
    assert len(pairs) == edges, "too few nodes for that many distinct edges"
    return {
        "nodes": made,
        "edges": [
            {"source": 1000 + a, "target": 1000 + b, "relation": "touching"} for a, b in pairs
        ],
    }


def refusal(response: httpx.Response, statuses: tuple[int, ...], names: str) -> dict[str, Any]:
    """An error answer of one of ``statuses`` whose message names ``names``; never a 500."""
    assert response.status_code in statuses, (response.status_code, response.text[:500])
    detail: dict[str, Any] = response.json()["detail"]
    assert names in detail["message"], detail
    return detail


@dataclass
class Watch:
    health: list[tuple[float, int]] = field(default_factory=list)
    answers: list[bool] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    peak_rss_mb: float = 0.0


@contextmanager
def beside(server: Server, body: dict[str, Any], expected: dict[str, Any]) -> Iterator[Watch]:
    """Probe ``/healthz`` every 0.1 s and run a well-behaved client (``/predict`` of ``body``,
    honouring Retry-After) while the block runs; then check that liveness answered within
    ``HEALTH_BOUND_S`` every time, the client's every answer equalled ``expected``, and the
    server's RSS stayed under ``RSS_BOUND_MB``."""
    watch, stop = Watch(), threading.Event()

    def probe() -> None:
        with httpx.Client(base_url=server.url, timeout=10) as client:
            while not stop.is_set():
                started = time.perf_counter()
                try:
                    status = client.get("/healthz").status_code
                except httpx.TransportError as error:
                    watch.failures.append(f"healthz: {error!r}")
                    status = 0
                watch.health.append((time.perf_counter() - started, status))
                watch.peak_rss_mb = max(watch.peak_rss_mb, rss_mb(server))
                stop.wait(0.1)

    def neighbour() -> None:
        headers = {"X-API-Key": NEIGHBOUR}
        with httpx.Client(base_url=server.url, timeout=30, headers=headers) as client:
            while not stop.is_set():
                response = client.post("/v1/models/maniac/predict", json=body)
                if response.status_code == 503 and "retry-after" in response.headers:
                    stop.wait(float(response.headers["retry-after"]))
                    continue
                ok = response.status_code == 200 and _same(response.json(), expected)
                if not ok:
                    watch.failures.append(
                        f"neighbour: {response.status_code} {response.text[:300]}"
                    )
                watch.answers.append(ok)
                stop.wait(0.05)

    threads = [threading.Thread(target=probe), threading.Thread(target=neighbour)]
    for thread in threads:
        thread.start()
    try:
        yield watch
    finally:
        deadline = time.monotonic() + 30  # the neighbour answered at least twice
        while len(watch.answers) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        stop.set()
        for thread in threads:
            thread.join(timeout=60)
    assert not watch.failures, watch.failures[:5]
    assert watch.health and all(status == 200 for _, status in watch.health)
    slowest = max(seconds for seconds, _ in watch.health)
    assert slowest < HEALTH_BOUND_S, f"/healthz took {slowest:.2f} s"
    assert watch.answers and all(watch.answers)
    assert watch.peak_rss_mb < RSS_BOUND_MB, f"RSS {watch.peak_rss_mb:.0f} MB"


def _same(got: dict[str, Any], want: dict[str, Any]) -> bool:
    return all(
        np.allclose(
            [got[h]["probabilities"][c] for c in want[h]["probabilities"]],
            list(want[h]["probabilities"].values()),
            atol=1e-5,
            rtol=0,
        )
        for h in ("recognition", "prediction")
    )
