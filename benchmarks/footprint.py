"""Footprint: start to ready, resident memory after 10,000 requests, the image size.

The server serves both models of the benchmark store (MANIAC and MSRC-9).
Start to ready is timed from spawning ``gnet serve`` to the first ``/readyz``
200, median of several cold starts. Memory is the server's VmRSS when ready
and after at least 10,000 ``/predict`` requests (wrk, MANIAC and MSRC-9
alternating in chunks). The image size is read from Docker when the service
image has been built (``docker compose build``), else reported as missing.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
from typing import Any

from benchmarks.common import build_store, save, table
from benchmarks.http_load import write_bodies, wrk
from benchmarks.server import Server

IMAGES = ("main-service", "gnet-service", "gnet")
DOCKER_SOCKETS = (None, "unix:///var/lib/docker-local/docker.sock")


def image_size(names: tuple[str, ...]) -> dict[str, Any]:
    """Size of the first service image Docker knows, trying the default and the local daemon."""
    if shutil.which("docker") is None:
        return {"size_mb": None, "why": "docker is not installed"}
    for host in DOCKER_SOCKETS:
        env = dict(os.environ, **({"DOCKER_HOST": host} if host else {}))
        for name in names:
            done = subprocess.run(
                ["docker", "image", "inspect", name, "--format", "{{json .Size}}"],
                capture_output=True,
                text=True,
                env=env,
            )
            if done.returncode == 0:
                return {"image": name, "size_mb": json.loads(done.stdout) / 1e6}
    return {"size_mb": None, "why": f"none of the images {list(names)} is built"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=5, help="cold starts to time")
    parser.add_argument("--requests", type=int, default=10_000)
    parser.add_argument("--image", action="append", help="service image name(s) to look for")
    args = parser.parse_args()
    store = build_store()
    bodies = write_bodies()
    ready = []
    for i in range(args.starts):
        with Server(store, log_name=f"server-start{i}") as server:
            ready.append(server.ready_s)
    with Server(store, log_name="server-footprint") as server:
        rss_ready = server.rss_mib()
        sent, errors, chunks = 0, 0, 0
        while sent < args.requests:
            name = ("maniac", "msrc9")[chunks % 2]
            key = "predict" if name == "maniac" else "msrc9"
            run = wrk(f"{server.url}/v1/models/{name}/predict", bodies[key], 8, 3)
            sent, errors, chunks = sent + run["requests"], errors + run["errors"], chunks + 1
        rss_after = server.rss_mib()
    image = image_size(tuple(args.image or IMAGES))
    results = {
        "start_to_ready_s": {"median": statistics.median(ready), "runs": ready},
        "rss_mib_ready": rss_ready,
        "rss_mib_after_requests": rss_after,
        "requests": sent,
        "errors": errors,
        "models": ["maniac", "msrc9"],
        "image": image,
    }
    size = f"{image['size_mb']:.0f} MB ({image['image']})" if image["size_mb"] else image["why"]
    print(
        table(
            [
                "start → ready (median)",
                "RSS ready",
                f"RSS after {sent:,} requests",
                "errors",
                "image",
            ],
            [
                [
                    f"{statistics.median(ready):.2f} s",
                    f"{rss_ready:.0f} MiB",
                    f"{rss_after:.0f} MiB",
                    errors,
                    size,
                ]
            ],
        )
    )
    save("footprint", results)


if __name__ == "__main__":
    main()
