"""Streaming keyframes against re-sending prefixes: 64 WebSocket streams vs ``/predict``.

A robot that streams keyframes over ``/v1/models/maniac/stream`` sends one
keyframe per step; one that uses ``/predict`` resends the whole sequence so
far each time (the last W keyframes are all a windowed model reads, but the
client cannot know which state a server keeps, so a stateless client sends
the prefix). 64 clients run concurrently, each streaming one real MANIAC test
demo keyframe by keyframe (demos assigned round the 16 test demos), first
over the WebSocket, then the same steps as full prefixes over HTTP; the two
alternate for ``--rounds`` rounds against one server, so they share whatever
else the machine does. Reported per path: keyframes answered per second, and
p50 / p99 of one step (send to answer), medians over the rounds; and the
ratio of keyframes/s, streaming over prefixes. The load generator is Python
on the same machine (asyncio, one process), which both paths pay alike.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.asyncio.client import connect

from benchmarks.common import build_store, data_root, guard, save, table
from benchmarks.server import Server

CLIENTS = 64
RETRIES = [0]  # prefix requests re-sent after a dropped keep-alive connection


def demos() -> list[list[dict[str, Any]]]:
    from training.data.maniac import load_maniac

    return [
        d.sequence.model_dump(mode="json")["keyframes"] for d in load_maniac(data_root())["test"]
    ]


async def _stream(url: str, frames: list[dict[str, Any]], times: list[float]) -> None:
    async with connect(url, max_size=None) as ws:
        for frame in frames:
            started = time.perf_counter()
            await ws.send(json.dumps(frame))
            reply = json.loads(await ws.recv())
            times.append(time.perf_counter() - started)
            if "error" in reply:
                raise RuntimeError(reply["error"])


async def _prefixes(
    http: httpx.AsyncClient, frames: list[dict[str, Any]], times: list[float]
) -> None:
    for t in range(len(frames)):
        body = {"keyframes": frames[: t + 1]}
        started = time.perf_counter()
        for attempt in range(3):
            try:  # a keep-alive connection the server just closed: once more, timed
                response = await http.post("/v1/models/maniac/predict", json=body)
                break
            except (httpx.ReadError, httpx.RemoteProtocolError):
                RETRIES[0] += 1
                if attempt == 2:
                    raise
        times.append(time.perf_counter() - started)
        response.raise_for_status()


async def one_round(server_url: str, path: str, work: list[list[dict[str, Any]]]) -> dict[str, Any]:
    times: list[float] = []
    started = time.perf_counter()
    if path == "stream":
        url = server_url.replace("http://", "ws://") + "/v1/models/maniac/stream"
        await asyncio.gather(*(_stream(url, frames, times) for frames in work))
    else:
        limits = httpx.Limits(max_connections=CLIENTS, max_keepalive_connections=CLIENTS)
        async with httpx.AsyncClient(base_url=server_url, limits=limits, timeout=120) as http:
            await asyncio.gather(*(_prefixes(http, frames, times) for frames in work))
    seconds = time.perf_counter() - started
    ordered = sorted(times)
    return {
        "keyframes": len(times),
        "keyframes_per_s": len(times) / seconds,
        "p50_ms": 1000 * ordered[len(ordered) // 2],
        "p99_ms": 1000 * ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--clients", type=int, default=CLIENTS)
    parser.add_argument(
        "--store",
        type=Path,
        help="serve this store (default: the benchmarks' own, trained if empty)",
    )
    parser.add_argument("--name", default="sequences", help="results/<name>.json")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    at_start = guard(args.force)
    store, all_demos = args.store or build_store(), demos()
    work = [all_demos[i % len(all_demos)] for i in range(args.clients)]
    runs: dict[str, list[dict[str, Any]]] = {"stream": [], "prefix": []}
    with Server(store, log_name="server-sequences", max_keyframes="256") as server:
        asyncio.run(one_round(server.url, "stream", work[:8]))  # warm-up
        asyncio.run(one_round(server.url, "prefix", work[:8]))
        for _ in range(args.rounds):
            for path in runs:
                runs[path].append(asyncio.run(one_round(server.url, path, work)))
    summary: dict[str, Any] = {"clients": args.clients, "rounds": args.rounds}
    rows = []
    for path, results in runs.items():
        figures = {
            key: statistics.median(r[key] for r in results)
            for key in ("keyframes_per_s", "p50_ms", "p99_ms")
        }
        figures["keyframes_per_round"] = results[0]["keyframes"]
        summary[path] = figures
        rows.append(
            [
                path,
                f"{figures['keyframes_per_s']:.0f}",
                f"{figures['p50_ms']:.1f}",
                f"{figures['p99_ms']:.1f}",
            ]
        )
    ratio = summary["stream"]["keyframes_per_s"] / summary["prefix"]["keyframes_per_s"]
    summary["ratio_stream_over_prefix"] = ratio
    summary["prefix_requests_resent"] = RETRIES[0]
    print(table(["path (64 clients)", "keyframes/s", "p50 ms", "p99 ms"], rows))
    print(f"streaming / full prefixes: {ratio:.2f}x keyframes/s")
    save(args.name, summary, at_start)


if __name__ == "__main__":
    main()
