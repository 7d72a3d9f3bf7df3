"""Refused work must not cost the others: ``/healthz`` while clients send batches refused.

Eight clients, each with a key of its own, post ``/predict/batch`` bodies of 64
instances × 256 small keyframes (``GNET_MAX_BATCH`` × ``GNET_MAX_KEYFRAMES``,
well under the body limit), as fast as they can, one at a time each: every one
is over the work budget (``GNET_MAX_REQUEST_WORK``) and refused with 422. A
ninth client asks ``/healthz`` every ``--probe-every`` seconds meanwhile. The
server runs the shipped limits and quotas. Reported: the worst and p99
``/healthz`` latency, how many took over 1 s, the refusals by status, and the
server's resident memory before and after (target: worst < 1 s, RSS + < 32 MB).

Guarded as every benchmark here is (:func:`benchmarks.common.guard`): the load
average, CPU and cores are printed and recorded, and above a 1-minute load of 1
nothing is saved unless ``--force``, which marks the JSON.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

from benchmarks.common import build_store, guard, save, table
from benchmarks.server import UNBOUNDED, Server

CLIENTS = 8
BATCH_PATH = "/v1/models/maniac/predict/batch"


def refused_body(instances: int, keyframes: int) -> bytes:
    """``instances`` sequences of ``keyframes`` one-node keyframes: small in bytes,
    large in work (every keyframe costs its family's per-keyframe units)."""
    keyframe = {"nodes": [{"id": 1, "label": "Hand"}], "edges": []}
    return json.dumps({"instances": [{"keyframes": [keyframe] * keyframes}] * instances}).encode()


async def _sender(url: str, key: str, body: bytes, until: float, outcomes: Counter[str]) -> None:
    headers = {"X-API-Key": key, "content-type": "application/json"}
    async with httpx.AsyncClient(base_url=url, timeout=60, headers=headers) as http:
        while time.perf_counter() < until:
            try:
                response = await http.post(BATCH_PATH, content=body)
            except httpx.TransportError:
                outcomes["closed"] += 1
                continue
            outcomes[str(response.status_code)] += 1


def _senders(url: str, keys: list[str], body: bytes, seconds: float, out: Any) -> None:
    """The senders in a process of their own, so that their uploads never slow the
    loop that times ``/healthz``."""

    async def main() -> Counter[str]:
        outcomes: Counter[str] = Counter()
        until = time.perf_counter() + seconds
        await asyncio.gather(*(_sender(url, k, body, until, outcomes) for k in keys))
        return outcomes

    out.put(dict(asyncio.run(main())))


async def _probe(url: str, seconds: float, every: float) -> list[float]:
    times: list[float] = []
    async with httpx.AsyncClient(base_url=url, timeout=60) as http:
        until = time.perf_counter() + seconds
        while time.perf_counter() < until:
            started = time.perf_counter()
            response = await http.get("/healthz")
            response.raise_for_status()
            times.append(time.perf_counter() - started)
            await asyncio.sleep(max(0.0, every - (time.perf_counter() - started)))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of refused load")
    parser.add_argument("--probe-every", type=float, default=0.25)
    parser.add_argument("--store", type=Path, help="serve this store (default: the benchmarks')")
    parser.add_argument("--name", default="refused_work", help="results/<name>.json")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    machine_at_start = guard(args.force)
    store = args.store or build_store()
    from service.settings import Settings

    shipped = Settings(store=str(store))
    body = refused_body(shipped.max_batch, shipped.max_keyframes)
    with tempfile.TemporaryDirectory(prefix="gnet-refused-") as scratch:
        keys = [f"refused-client-{i}-key-0123456789abcdef" for i in range(CLIENTS)]
        path = Path(scratch) / "keys.json"
        path.write_text(json.dumps({"clients": [{"client": k[:16], "key": k} for k in keys]}))
        limits: dict[str, Any] = {name: str(getattr(shipped, name)) for name in UNBOUNDED}
        with Server(
            store, log_name="server-refused", api_keys_file=str(path), models="maniac", **limits
        ) as server:
            idle = asyncio.run(_probe(server.url, 3.0, args.probe_every))
            rss_before = server.rss_mib()
            results: Any = multiprocessing.Queue()
            senders = multiprocessing.Process(
                target=_senders, args=(server.url, keys, body, args.duration, results)
            )
            senders.start()
            probed = asyncio.run(_probe(server.url, args.duration, args.probe_every))
            outcomes = results.get(timeout=120)
            senders.join(timeout=30)
            rss_after = server.rss_mib()
            errors = server.errors_logged()
    ordered = sorted(probed)
    figures = {
        "clients": CLIENTS,
        "body_bytes": len(body),
        "instances": shipped.max_batch,
        "keyframes_per_instance": shipped.max_keyframes,
        "duration_s": args.duration,
        "healthz_idle_worst_ms": 1000 * max(idle),
        "healthz_probes": len(probed),
        "healthz_worst_ms": 1000 * ordered[-1],
        "healthz_p99_ms": 1000 * ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        "healthz_p50_ms": 1000 * ordered[len(ordered) // 2],
        "healthz_over_1s": sum(t > 1 for t in probed),
        "refusals": outcomes,
        "rss_before_mib": rss_before,
        "rss_after_mib": rss_after,
        "rss_growth_mib": rss_after - rss_before,
        "server_errors_logged": errors,
        "meets_target": ordered[-1] < 1 and rss_after - rss_before < 32,
    }
    print(
        table(
            ["/healthz under refused batches", "value"],
            [
                ["probes", figures["healthz_probes"]],
                ["p50 ms", f"{figures['healthz_p50_ms']:.1f}"],
                ["p99 ms", f"{figures['healthz_p99_ms']:.1f}"],
                ["worst ms", f"{figures['healthz_worst_ms']:.1f}"],
                ["over 1 s", figures["healthz_over_1s"]],
                ["refusals", json.dumps(outcomes)],
                ["RSS MiB before → after", f"{rss_before:.1f} → {rss_after:.1f}"],
            ],
        )
    )
    save(args.name, figures, machine_at_start)


if __name__ == "__main__":
    main()
