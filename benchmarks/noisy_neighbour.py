"""Eight well-behaved clients with and without one abusive client beside them (issue 18).

Each well-behaved client has its own API key and posts real MANIAC test windows to
``/v1/models/maniac/predict``, one request at a time, honouring ``Retry-After``.
The abusive client has a key too and sends the heaviest ``/predict`` the default
limits allow (keyframes of GNET_MAX_EDGES edges, as many as the body limit holds),
``--abuser-concurrency`` at a time, as fast as it can. The server runs with the
shipped limits and quotas (not the benchmarks' lifted ones: they are what is
measured), plus ``GNET_CALLER_BYTES_PER_S`` = ``--bytes-per-s`` (default 2 MiB/s,
each good client sends ~0.1 MiB/s): the byte rate is off by default, because
behind a proxy without keys all clients are one caller, and a deployment with
keys sets it. The two phases alternate for ``--rounds`` rounds against one server.

Reported: the well-behaved clients' requests per second and p99 latency without
and with the abuser (medians over the rounds), their ratios, and what the
abuser got (answers, refusals by status). The issue's target: with the abuser
they keep >= 80 % of their requests per second and their p99 stays <= 2x.

The load average is recorded at the start; with a 1-minute load above 1 the
figures are printed but not saved (another workload would be in them) unless
``--force``. ``--duration 1 --rounds 1`` is a smoke run.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import statistics
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx

from benchmarks.common import build_store, guard, load_inputs, save, table
from benchmarks.server import UNBOUNDED, Server

GOOD = 8
PREDICT = "/v1/models/maniac/predict"


def keys_file(folder: Path) -> tuple[Path, list[str], str]:
    good = [f"good-client-{i}-key-0123456789abcdef" for i in range(GOOD)]
    abuser = "abusive-client-key-0123456789abcdef"
    clients = [{"client": f"good-{i}", "key": key} for i, key in enumerate(good)]
    clients.append({"client": "abuser", "key": abuser})
    path = folder / "keys.json"
    path.write_text(json.dumps({"clients": clients}))
    return path, good, abuser


def served_node_cap(store: Path, model: str = "maniac") -> int | None:
    """The most nodes a keyframe may hold for the version the service will serve
    (``max_tracks`` of a chain family's spec), or None when its family has no cap."""
    from model_store import open_store

    opened = open_store(str(store))
    found = opened.load(model)
    spec = json.loads(opened.read_bytes(found, "model.json")).get("spec", {})
    cap = spec.get("max_tracks")
    return int(cap) if cap is not None else None


def heaviest_body(
    window: dict[str, Any], max_edges: int, max_body: int, max_nodes: int | None = None
) -> dict[str, Any]:
    """Keyframes of ``max_edges`` distinct edges each (nodes copied from a real keyframe),
    as many as fit in the body limit: the most work one request may carry. With
    ``max_nodes`` (the model's track cap), no more nodes than the model admits, and as
    many edges as those nodes can have, so the body is parsed and run rather than refused
    before its parse."""
    real = window["keyframes"][-1]
    nodes = 1
    while nodes * (nodes - 1) < max_edges and (max_nodes is None or nodes < max_nodes):
        nodes += 1
    made = [{**real["nodes"][i % len(real["nodes"])], "id": 1000 + i} for i in range(nodes)]
    pairs = [(a, b) for a in range(nodes) for b in range(nodes) if a != b][:max_edges]
    edges = [{"source": 1000 + a, "target": 1000 + b, "relation": "touching"} for a, b in pairs]
    keyframe = {"nodes": made, "edges": edges}
    size = len(json.dumps(keyframe)) + 2
    count = max(1, (max_body - 64) // size)
    return {"keyframes": [keyframe] * count}


async def _good(
    url: str, key: str, bodies: list[dict[str, Any]], until: float, times: list[float]
) -> None:
    async with httpx.AsyncClient(base_url=url, timeout=60, headers={"X-API-Key": key}) as http:
        i = 0
        while time.perf_counter() < until:
            started = time.perf_counter()
            response = await http.post(PREDICT, json=bodies[i % len(bodies)])
            if response.status_code == 503 and "retry-after" in response.headers:
                await asyncio.sleep(float(response.headers["retry-after"]))
                continue
            response.raise_for_status()
            times.append(time.perf_counter() - started)
            i += 1


async def _abuse(url: str, key: str, body: bytes, until: float, outcomes: Counter[int]) -> None:
    headers = {"X-API-Key": key, "content-type": "application/json"}
    async with httpx.AsyncClient(base_url=url, timeout=60, headers=headers) as http:
        while time.perf_counter() < until:
            try:
                response = await http.post(PREDICT, content=body)
            except httpx.TransportError:  # refused unread: the server closed the connection
                outcomes[0] += 1
                continue
            outcomes[response.status_code] += 1
            if response.status_code >= 500 and response.status_code != 503:
                raise RuntimeError(f"the abuser got {response.status_code}: {response.text}")


def _abuser_process(
    url: str, key: str, body: bytes, seconds: float, concurrency: int, out: Any
) -> None:
    """The abuser in a process of its own, so that its uploads never slow the event loop
    that times the well-behaved clients (one loop for both measured the load generator)."""

    async def main() -> Counter[int]:
        outcomes: Counter[int] = Counter()
        until = time.perf_counter() + seconds
        await asyncio.gather(*(_abuse(url, key, body, until, outcomes) for _ in range(concurrency)))
        return outcomes

    out.put(dict(asyncio.run(main())))


async def phase(
    url: str,
    good: list[str],
    bodies: list[dict[str, Any]],
    seconds: float,
    abuser: tuple[str, bytes, int] | None,
) -> dict[str, Any]:
    times: list[float] = []
    outcomes: Counter[int] = Counter()
    until = time.perf_counter() + seconds
    tasks = [_good(url, key, bodies[i::GOOD], until, times) for i, key in enumerate(good)]
    process: multiprocessing.Process | None = None
    results: Any = multiprocessing.Queue()
    if abuser is not None:
        key, body, concurrency = abuser
        process = multiprocessing.Process(
            target=_abuser_process,
            args=(url, key, body, seconds, concurrency, results),
            daemon=True,  # ended with the benchmark, whatever ends it
        )
        process.start()
    started = time.perf_counter()
    await asyncio.gather(*tasks)
    elapsed = time.perf_counter() - started
    if process is not None:
        outcomes.update(results.get(timeout=120))
        process.join(timeout=30)
    ordered = sorted(times) or [float("nan")]
    return {
        "requests": len(times),
        "requests_per_s": len(times) / elapsed,
        "p50_ms": 1000 * ordered[len(ordered) // 2],
        "p99_ms": 1000 * ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
        "abuser": {str(status or "closed"): n for status, n in sorted(outcomes.items())},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per phase")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--abuser-concurrency", type=int, default=16)
    parser.add_argument(
        "--bytes-per-s", type=float, default=2 * 2**20, help="GNET_CALLER_BYTES_PER_S (0: off)"
    )
    parser.add_argument("--store", type=Path, help="serve this store (default: the benchmarks')")
    parser.add_argument(
        "--force", action="store_true", help="save the figures even on a loaded machine"
    )
    parser.add_argument("--name", default="noisy_neighbour", help="results/<name>.json")
    args = parser.parse_args()
    at_start = guard(args.force)
    load_at_start = at_start["load_average_1m"]
    store = args.store or build_store()
    inputs = load_inputs()
    from service.settings import Settings

    shipped = Settings(store=str(store))
    with tempfile.TemporaryDirectory(prefix="gnet-noisy-") as scratch:
        keys, good, abuser_key = keys_file(Path(scratch))
        # The shipped limits and quotas, not the benchmarks' lifted ones (UNBOUNDED).
        limits: dict[str, Any] = {name: str(getattr(shipped, name)) for name in UNBOUNDED}
        limits["caller_bytes_per_s"] = str(args.bytes_per_s)
        heavy = heaviest_body(
            inputs.maniac_bodies[0],
            shipped.max_edges,
            shipped.max_body_bytes,
            served_node_cap(store),
        )
        body = json.dumps(heavy).encode()
        abuser = (abuser_key, body, args.abuser_concurrency)
        runs: dict[str, list[dict[str, Any]]] = {"alone": [], "with_abuser": []}
        with Server(
            store, log_name="server-noisy", api_keys_file=str(keys), models="maniac", **limits
        ) as server:
            asyncio.run(phase(server.url, good, inputs.maniac_bodies, 1.0, None))  # warm-up
            for _ in range(args.rounds):
                runs["alone"].append(
                    asyncio.run(phase(server.url, good, inputs.maniac_bodies, args.duration, None))
                )
                runs["with_abuser"].append(
                    asyncio.run(
                        phase(server.url, good, inputs.maniac_bodies, args.duration, abuser)
                    )
                )
            errors = server.errors_logged()
    summary: dict[str, Any] = {
        "good_clients": GOOD,
        "abuser_concurrency": args.abuser_concurrency,
        "caller_bytes_per_s": args.bytes_per_s,
        "abuser_body_bytes": len(body),
        "abuser_keyframes": len(heavy["keyframes"]),
        "duration_s": args.duration,
        "rounds": args.rounds,
        "load_average_at_start": load_at_start,
        "server_errors_logged": errors,
    }
    rows = []
    for name, results in runs.items():
        figures: dict[str, Any] = {
            key: statistics.median(r[key] for r in results)
            for key in ("requests_per_s", "p50_ms", "p99_ms")
        }
        figures["abuser"] = results[-1]["abuser"]
        summary[name] = figures
        rows.append(
            [
                name,
                f"{figures['requests_per_s']:.1f}",
                f"{figures['p50_ms']:.1f}",
                f"{figures['p99_ms']:.1f}",
                json.dumps(figures["abuser"]),
            ]
        )
    kept = summary["with_abuser"]["requests_per_s"] / summary["alone"]["requests_per_s"]
    p99 = summary["with_abuser"]["p99_ms"] / summary["alone"]["p99_ms"]
    summary["requests_per_s_kept"] = kept
    summary["p99_ratio"] = p99
    summary["meets_target"] = kept >= 0.8 and p99 <= 2.0
    header = ["8 good clients", "req/s", "p50 ms", "p99 ms", "abuser's answers"]
    print(table(header, rows))
    print(
        f"with the abuser: {100 * kept:.0f} % of the req/s, p99 x{p99:.2f} (target >= 80 %, <= 2x)"
    )
    print(f"load average at start {load_at_start:.2f}; server errors logged: {errors}")
    save(args.name, summary, at_start)


if __name__ == "__main__":
    main()
