"""HTTP: ``wrk`` against ``gnet serve`` — predict, predict/batch and the echo route.

The load generator is ``wrk`` (C, from Debian's package), one thread, with
``wrk/bodies.lua`` posting the real MANIAC test windows in turn. The echo
route (``GNET_BENCH_ECHO=true``) parses and validates the same body with the
same schema, resolves the model and checks the limits, but runs no model:
predict ÷ echo is how close the service is to its own ceiling. At each
concurrency the three routes run back to back, so each ratio comes from
adjacent measurements of one run. wrk shares the 2 cores with the server.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import urllib.request
from pathlib import Path
from typing import Any

from benchmarks.common import WORK, build_store, guard, load_inputs, save, table
from benchmarks.server import Server

CONCURRENCY = (1, 8, 32)
BATCH = 64  # instances per /predict/batch request (GNET_MAX_BATCH's default)
WRK_SCRIPT = Path(__file__).with_name("wrk") / "bodies.lua"


def write_bodies() -> dict[str, Path]:
    """JSON-lines files of request bodies: one per test window, and batches of 64."""
    inputs = load_inputs()
    WORK.mkdir(parents=True, exist_ok=True)
    windows = inputs.maniac_bodies
    single = WORK / "bodies-predict.jsonl"
    single.write_text("".join(json.dumps(b, separators=(",", ":")) + "\n" for b in windows))
    batch = WORK / "bodies-batch.jsonl"
    # 16 batches, each 64 consecutive windows from a different offset (wrapping around).
    lines = []
    for start in range(0, len(windows), max(1, len(windows) // 16)):
        chosen = [windows[(start + i) % len(windows)] for i in range(BATCH)]
        lines.append(json.dumps({"instances": chosen}, separators=(",", ":")) + "\n")
    batch.write_text("".join(lines))
    msrc9 = WORK / "bodies-msrc9.jsonl"
    msrc9.write_text(
        "".join(json.dumps(b, separators=(",", ":")) + "\n" for b in inputs.msrc9_bodies)
    )
    return {"predict": single, "batch": batch, "msrc9": msrc9}


def wrk(
    url: str,
    bodies: Path,
    connections: int,
    seconds: int,
    script: Path = WRK_SCRIPT,
    cpus: str | None = None,
) -> dict[str, Any]:
    """One wrk run; requests/s, latency percentiles (ms) and every kind of error.

    ``script`` reads ``bodies`` (default ``wrk/bodies.lua``: JSON lines); ``cpus``
    pins wrk to these CPUs (``taskset -c``)."""
    if shutil.which("wrk") is None:
        sys.exit("wrk is not installed: apt-get install -y wrk")
    pin = ["taskset", "-c", cpus] if cpus is not None else []
    done = subprocess.run(
        [
            *pin,
            "wrk",
            "-t1",
            f"-c{connections}",
            f"-d{seconds}s",
            "--timeout",
            "10s",
            "-s",
            str(script),
            url,
            "--",
            str(bodies),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    line = next(x for x in done.stdout.splitlines() if x.startswith("WRK_JSON "))
    raw = json.loads(line.removeprefix("WRK_JSON "))
    duration = raw["duration_us"] / 1e6
    return {
        "connections": connections,
        "seconds": duration,
        "requests": raw["requests"],
        "requests_per_s": raw["requests"] / duration,
        "p50_ms": raw["latency_us"]["p50"] / 1000,
        "p90_ms": raw["latency_us"]["p90"] / 1000,
        "p99_ms": raw["latency_us"]["p99"] / 1000,
        "max_ms": raw["latency_us"]["max"] / 1000,
        "errors": sum(raw["errors"].values()),
        "error_kinds": raw["errors"],
    }


def check_routes(url: str, bodies: dict[str, Path]) -> None:
    """Each route answers 200 on the first body before any load is put on it."""
    for route, key in (("predict", "predict"), ("echo", "predict"), ("predict/batch", "batch")):
        body = bodies[key].read_text().splitlines()[0].encode()
        request = urllib.request.Request(
            f"{url}/v1/models/maniac/{route}", body, {"Content-Type": "application/json"}
        )
        with urllib.request.urlopen(request, timeout=30) as response:
            assert response.status == 200, (route, response.status)


def run_routes(server: Server, bodies: dict[str, Path], seconds: int) -> dict[str, Any]:
    base = f"{server.url}/v1/models"
    routes = {
        "echo": (f"{base}/maniac/echo", bodies["predict"]),
        "predict": (f"{base}/maniac/predict", bodies["predict"]),
        "batch": (f"{base}/maniac/predict/batch", bodies["batch"]),
    }
    for url, file in routes.values():  # warm-up: connections, caches, the thread pool
        wrk(url, file, 8, 2)
    runs: dict[str, Any] = {}
    for connections in CONCURRENCY:
        for route, (url, file) in routes.items():
            result = wrk(url, file, connections, seconds)
            if route == "batch":
                result["graphs_per_s"] = result["requests_per_s"] * BATCH
            runs[f"{route}/c{connections}"] = result
            print(
                f"  {route:8} c={connections:<3} {result['requests_per_s']:8.0f} req/s  "
                f"p50 {result['p50_ms']:7.2f} ms  p99 {result['p99_ms']:7.2f} ms  "
                f"errors {result['errors']}",
                flush=True,
            )
    runs["msrc9_predict/c8"] = wrk(f"{base}/msrc9/predict", bodies["msrc9"], 8, seconds)
    return runs


def summarise(runs: dict[str, Any]) -> tuple[dict[str, Any], list[list[Any]]]:
    summary: dict[str, Any] = {}
    rows = []
    for c in CONCURRENCY:
        echo, predict, batch = (runs[f"{r}/c{c}"] for r in ("echo", "predict", "batch"))
        summary[f"c{c}"] = {
            "predict_over_echo_throughput": predict["requests_per_s"] / echo["requests_per_s"],
            "predict_p99_over_echo_p99": predict["p99_ms"] / echo["p99_ms"],
            "batch_graphs_per_s": batch["graphs_per_s"],
        }
        for route, r in (("echo", echo), ("predict", predict), ("predict/batch ×64", batch)):
            rows.append(
                [
                    route,
                    c,
                    f"{r['requests_per_s']:,.0f}",
                    f"{r['graphs_per_s']:,.0f}" if "graphs_per_s" in r else "",
                    f"{r['p50_ms']:.2f}",
                    f"{r['p99_ms']:.2f}",
                    r["errors"],
                ]
            )
    return summary, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=10, help="per wrk run")
    parser.add_argument("--name", default="http", help="results/<name>.json")
    parser.add_argument(
        "--setting",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra GNET_* setting for the server, e.g. micro_batch_wait_ms=2",
    )
    parser.add_argument("--store", type=Path, help="serve this store (default: the benchmarks')")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    at_start = guard(args.force)
    store = args.store or build_store()
    bodies = write_bodies()
    settings = dict(s.split("=", 1) for s in args.setting)
    with Server(store, log_name=f"server-{args.name}", bench_echo="true", **settings) as server:
        check_routes(server.url, bodies)
        runs = run_routes(server, bodies, args.seconds)
        errors_logged = server.errors_logged()
    summary, rows = summarise(runs)
    print(
        table(
            ["route", "concurrency", "requests/s", "graphs/s", "p50 ms", "p99 ms", "errors"], rows
        )
    )
    for c in CONCURRENCY:
        s = summary[f"c{c}"]
        print(
            f"c={c}: predict/echo throughput {s['predict_over_echo_throughput']:.2f}, "
            f"p99 ratio {s['predict_p99_over_echo_p99']:.2f}"
        )
    save(
        args.name,
        {
            "settings": settings,
            "wrk": "wrk -t1 -cC --timeout 10s -s benchmarks/wrk/bodies.lua",
            "seconds_per_run": args.seconds,
            "runs": runs,
            "summary": summary,
            "server_error_log_lines": errors_logged,
        },
        at_start,
    )


if __name__ == "__main__":
    main()
