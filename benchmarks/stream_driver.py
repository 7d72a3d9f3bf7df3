"""Eight WebSocket streams kept busy for a while: the sequence-step load of the profiler.

``python -m benchmarks.stream_driver ws://HOST:PORT/v1/models/maniac/stream SECONDS``:
each of 8 clients streams real MANIAC test demos one keyframe a message, a new
connection (a new sequence) per demo, until the time is up; the answers are read
and an error answer stops the run.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from typing import Any

from websockets.asyncio.client import connect

CLIENTS = 8


async def _client(url: str, demos: list[list[dict[str, Any]]], offset: int, until: float) -> int:
    steps, k = 0, offset
    while time.perf_counter() < until:
        async with connect(url, max_size=None) as ws:
            for frame in demos[k % len(demos)]:
                await ws.send(json.dumps(frame))
                reply = json.loads(await ws.recv())
                if "error" in reply:
                    raise RuntimeError(reply["error"])
                steps += 1
                if time.perf_counter() >= until:
                    break
        k += 1
    return steps


async def drive(url: str, seconds: float) -> int:
    from benchmarks.sequences import demos

    found = demos()
    until = time.perf_counter() + seconds
    counts = await asyncio.gather(*(_client(url, found, i, until) for i in range(CLIENTS)))
    return sum(counts)


if __name__ == "__main__":
    print(f"steps {asyncio.run(drive(sys.argv[1], float(sys.argv[2])))}")
