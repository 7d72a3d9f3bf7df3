"""GNET_ORT_CHUNK: /predict/batch and /predict over HTTP, chunked against one call.

Two servers of the same code over the same store, one with ``GNET_ORT_CHUNK=64``
(a 64-window batch is one onnxruntime call, as before the setting) and one
with the default 16. wrk alternates between them, round by round, so they
share whatever else the machine does; the ratios are of the rounds' medians.
"""

from __future__ import annotations

import argparse
import statistics
from typing import Any

from benchmarks.common import build_store, save, table
from benchmarks.http_load import BATCH, write_bodies, wrk
from benchmarks.server import Server

CHUNKS = (64, 16)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    store, bodies = build_store(), write_bodies()
    routes = {
        "batch": ("predict/batch", bodies["batch"], 1),
        "predict": ("predict", bodies["predict"], 8),
    }
    servers = {c: Server(store, log_name=f"server-chunk{c}", ort_chunk=str(c)) for c in CHUNKS}
    runs: dict[str, list[dict[str, Any]]] = {}
    try:
        for server in servers.values():  # warm-up
            for route, file, connections in routes.values():
                wrk(f"{server.url}/v1/models/maniac/{route}", file, connections, 2)
        for _ in range(args.rounds):
            for name, (route, file, connections) in routes.items():
                for chunk, server in servers.items():
                    url = f"{server.url}/v1/models/maniac/{route}"
                    runs.setdefault(f"{name}/chunk{chunk}", []).append(
                        wrk(url, file, connections, args.seconds)
                    )
    finally:
        for server in servers.values():
            server.stop()
    summary: dict[str, Any] = {}
    rows = []
    for key, results in runs.items():
        per_s = statistics.median(r["requests_per_s"] for r in results)
        graphs = per_s * (BATCH if key.startswith("batch") else 1)
        p99 = statistics.median(r["p99_ms"] for r in results)
        errors = sum(r["errors"] for r in results)
        summary[key] = {"graphs_per_s": graphs, "p99_ms": p99, "errors": errors}
        rows.append([key, f"{graphs:.0f}", f"{p99:.1f}", errors])
    for name in routes:
        summary[f"{name}_ratio_16_over_64"] = (
            summary[f"{name}/chunk16"]["graphs_per_s"] / summary[f"{name}/chunk64"]["graphs_per_s"]
        )
    print(table(["route/setting", "graphs/s", "p99 ms", "errors"], rows))
    for name in routes:
        print(f"{name}: chunk 16 / chunk 64 = {summary[f'{name}_ratio_16_over_64']:.2f}")
    save(
        "ort_chunk",
        {"seconds_per_run": args.seconds, "rounds": args.rounds, "runs": runs, "summary": summary},
    )


if __name__ == "__main__":
    main()
