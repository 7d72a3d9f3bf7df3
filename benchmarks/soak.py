"""Soak: 10 minutes at concurrency 16 — resident memory over time, and every error.

Two wrk processes of 8 connections each post MANIAC test windows and MSRC-9
graphs to ``/predict`` for the whole duration while the server's VmRSS is
sampled every few seconds. Growth is measured from the RSS after a short
warm-up at the same load (the first allocations of the thread pool, arenas
and caches are not a leak) to the end. Errors are wrk's (connect, read,
write, timeout, non-2xx) plus error-level lines in the server log.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from typing import Any

from benchmarks import processes
from benchmarks.common import build_store, save, table
from benchmarks.http_load import WRK_SCRIPT, write_bodies
from benchmarks.server import Server


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=600)
    parser.add_argument("--warmup", type=int, default=20, help="seconds before the baseline")
    parser.add_argument("--every", type=float, default=5.0, help="RSS sampling period")
    args = parser.parse_args()
    store = build_store()
    bodies = write_bodies()
    with Server(store, log_name="server-soak") as server:
        rss_ready = server.rss_mib()
        base = f"{server.url}/v1/models"
        jobs = [
            processes.start(
                [
                    "wrk",
                    "-t1",
                    "-c8",
                    f"-d{args.seconds}s",
                    "--timeout",
                    "10s",
                    "-s",
                    str(WRK_SCRIPT),
                    f"{base}/{name}/predict",
                    "--",
                    str(bodies[key]),
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
            )
            for name, key in (("maniac", "predict"), ("msrc9", "msrc9"))
        ]
        started = time.monotonic()
        samples: list[dict[str, float]] = []
        while any(job.poll() is None for job in jobs):
            samples.append({"t_s": time.monotonic() - started, "rss_mib": server.rss_mib()})
            time.sleep(args.every)
        outputs = [job.communicate()[0] for job in jobs]
        errors_logged = server.errors_logged()
    runs: list[dict[str, Any]] = []
    for output in outputs:
        line = next(x for x in output.splitlines() if x.startswith("WRK_JSON "))
        runs.append(json.loads(line.removeprefix("WRK_JSON ")))
    baseline = next(s["rss_mib"] for s in samples if s["t_s"] >= args.warmup)
    final = samples[-1]["rss_mib"]
    peak = max(s["rss_mib"] for s in samples)
    requests = sum(r["requests"] for r in runs)
    errors = sum(sum(r["errors"].values()) for r in runs)
    results = {
        "seconds": args.seconds,
        "connections": 16,
        "requests": requests,
        "requests_per_s": requests / args.seconds,
        "wrk_errors": errors,
        "server_error_log_lines": errors_logged,
        "rss_mib_ready": rss_ready,
        "rss_mib_baseline": baseline,
        "rss_mib_final": final,
        "rss_mib_peak": peak,
        "growth_from_baseline": final / baseline - 1,
        "p99_ms": [r["latency_us"]["p99"] / 1000 for r in runs],
        "samples": samples,
        "runs": runs,
    }
    print(
        table(
            [
                "seconds",
                "requests",
                "errors",
                "RSS ready",
                f"RSS at {args.warmup} s",
                "RSS end",
                "peak",
                "growth",
            ],
            [
                [
                    args.seconds,
                    f"{requests:,}",
                    errors + errors_logged,
                    f"{rss_ready:.0f} MiB",
                    f"{baseline:.0f} MiB",
                    f"{final:.0f} MiB",
                    f"{peak:.0f} MiB",
                    f"{100 * results['growth_from_baseline']:+.1f} %",
                ]
            ],
        )
    )
    save("soak", results)


if __name__ == "__main__":
    main()
