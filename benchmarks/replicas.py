"""Replicas: requests/s through haproxy with 1, 2 and 3 ``gnet serve`` replicas over one S3
store, and the cold start of a replica from an empty cache.

Real processes, all on this machine: SeaweedFS (``weed mini``) holds the
store, each replica has its own fresh ``GNET_CACHE_DIR``, haproxy runs the
shipped configuration (``deploy/haproxy``), ``wrk`` (one thread, 16
connections) posts the MANIAC test windows to ``/v1/models/maniac/predict``.
Everything shares the machine's 2 cores: wrk, haproxy, SeaweedFS and every
replica. So this measures where the ceiling is, not how replicas scale on
separate machines: with one replica the replica is the bottleneck (one core
for the model, the other for wrk and haproxy); a second replica can only use
what is left of the second core, and a third adds processes but no core.

    python -m benchmarks.replicas            # ~2 minutes; prints a table, saves JSON
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import time
import uuid
from pathlib import Path
from typing import Any

from benchmarks.common import WORK, build_store, save, table
from benchmarks.http_load import write_bodies, wrk
from benchmarks.server import Server
from gnet_testing.haproxy import Haproxy
from gnet_testing.seaweedfs import BUCKET, SeaweedFS
from model_store import ModelStore, copy_version
from model_store._s3_objects import Objects, make_client
from model_store._s3_store import S3Store

SECONDS = 10
CONNECTIONS = 16


def seaweedfs(folder: Path) -> SeaweedFS:
    server = SeaweedFS(folder).start()
    os.environ.update(server.env())
    return server


def s3_copy(source: Path) -> S3Store:
    """The trained MANIAC version, published into a fresh prefix of the bucket."""
    store = S3Store(Objects(make_client(), BUCKET, f"bench-{uuid.uuid4().hex[:8]}/"))
    trained = ModelStore(source)
    copy_version(trained, store, "maniac", trained.load("maniac").version)
    store.promote("maniac", 1)
    return store


def haproxy(folder: Path, servers: list[str]) -> tuple[subprocess.Popen[str], str]:
    folder.mkdir(parents=True, exist_ok=True)
    proxy = Haproxy(folder, servers)
    proxy.wait_routing()
    return proxy.proc, proxy.url


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--source", type=Path, help="a folder store holding maniac (default: train one)"
    )
    args = parser.parse_args()
    source = args.source or build_store()
    bodies = write_bodies()["predict"]
    folder = WORK / "replicas"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    weed = seaweedfs(folder / "seaweedfs")
    rows: list[dict[str, Any]] = []
    replicas: list[Server] = []
    try:
        store = s3_copy(source)
        for count in (1, 2, 3):
            cache = folder / f"cache-{count}"
            started = time.perf_counter()
            replicas.append(
                Server(
                    store.url, log_name=f"replica-{count}", models="maniac",
                    cache_dir=str(cache), reload_interval_s="1",
                )
            )  # fmt: skip
            cold = time.perf_counter() - started
            proc, url = haproxy(folder / f"haproxy-{count}", [r.url[7:] for r in replicas])
            try:
                through = wrk(f"{url}/v1/models/maniac/predict", bodies, CONNECTIONS, SECONDS)
            finally:
                proc.terminate()
                proc.wait(timeout=10)
            row = {"replicas": count, "cold_start_s": round(cold, 2), **through}
            if count == 1:
                direct = wrk(
                    f"{replicas[0].url}/v1/models/maniac/predict", bodies, CONNECTIONS, SECONDS
                )
                row["direct_requests_per_s"] = direct["requests_per_s"]
            rows.append(row)
            print(f"{count} replica(s): {through['requests_per_s']:.0f} req/s", flush=True)
    finally:
        for replica in replicas:
            replica.stop()
        weed.stop()
    cells = [
        [
            r["replicas"],
            f"{r['requests_per_s']:.0f}",
            f"{r['p50_ms']:.1f}",
            f"{r['p99_ms']:.1f}",
            r["errors"],
            r["cold_start_s"],
        ]
        for r in rows
    ]
    header = ["replicas", "req/s via haproxy", "p50 ms", "p99 ms", "errors", "cold start s"]
    print(table(header, cells))
    print(f"one replica without haproxy: {rows[0]['direct_requests_per_s']:.0f} req/s")
    save("replicas", {"connections": CONNECTIONS, "seconds": SECONDS, "rows": rows})


if __name__ == "__main__":
    main()
