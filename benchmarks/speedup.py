"""Before/after of the service's speed work, both servers measured in one run.

The code before the work (``--before``, default the commit that added the
echo route) is checked out into ``benchmarks/.work/before`` and served
beside the current code, both over the same store. uvloop and httptools did
not exist for the old code, so they are hidden from it (uvicorn then falls
back to asyncio and h11, as it did). For each route and round, wrk runs
against the old server then the new one, rounds alternating, so the two
share whatever else the machine is doing; the medians of the rounds give the
ratios.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
from pathlib import Path
from typing import Any

from benchmarks.common import REPO, WORK, build_store, save, table
from benchmarks.http_load import write_bodies, wrk
from benchmarks.server import Server

BEFORE = "c86a85b"  # benchmarks and the echo route, no speed work yet


def checkout(commit: str) -> tuple[Path, str]:
    tree = WORK / "before"
    subprocess.run(
        ["git", "worktree", "remove", "--force", str(tree)], cwd=REPO, capture_output=True
    )
    subprocess.run(
        ["git", "worktree", "add", "--detach", str(tree), commit],
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    hide = WORK / "hide-fast-http"
    hide.mkdir(parents=True, exist_ok=True)
    for name in ("uvloop", "httptools"):
        (hide / f"{name}.py").write_text(f'raise ImportError("{name} hidden by speedup.py")\n')
    return tree, str(hide)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE, help="commit of the old code")
    parser.add_argument("--seconds", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--connections", type=int, default=8)
    args = parser.parse_args()
    store = build_store()
    bodies = write_bodies()
    tree, hide = checkout(args.before)
    old = Server(store, log_name="server-before", tree=tree, python_path=hide, bench_echo="true")
    new = Server(store, log_name="server-after", bench_echo="true")
    runs: dict[str, list[dict[str, Any]]] = {}
    try:
        routes = {"echo": "predict", "predict": "predict", "predict/batch": "batch"}
        for server in (old, new):  # warm-up
            for route, key in routes.items():
                wrk(f"{server.url}/v1/models/maniac/{route}", bodies[key], 8, 2)
        for _ in range(args.rounds):
            for route, key in routes.items():
                for label, server in (("before", old), ("after", new)):
                    url = f"{server.url}/v1/models/maniac/{route}"
                    result = wrk(url, bodies[key], args.connections, args.seconds)
                    runs.setdefault(f"{label}/{route}", []).append(result)
    finally:
        old.stop()
        new.stop()
    summary: dict[str, Any] = {}
    rows = []
    for route in routes:
        med = {
            label: {
                k: statistics.median(r[k] for r in runs[f"{label}/{route}"])
                for k in ("requests_per_s", "p50_ms", "p99_ms")
            }
            for label in ("before", "after")
        }
        errors = sum(r["errors"] for label in ("before", "after") for r in runs[f"{label}/{route}"])
        speedup = med["after"]["requests_per_s"] / med["before"]["requests_per_s"]
        summary[route] = {**med, "throughput_ratio": speedup, "errors": errors}
        rows.append(
            [
                route,
                f"{med['before']['requests_per_s']:,.0f}",
                f"{med['after']['requests_per_s']:,.0f}",
                f"{speedup:.2f}×",
                f"{med['before']['p99_ms']:.1f}",
                f"{med['after']['p99_ms']:.1f}",
                errors,
            ]
        )
    print(
        table(
            [
                f"route (c={args.connections})",
                "before req/s",
                "after req/s",
                "ratio",
                "before p99 ms",
                "after p99 ms",
                "errors",
            ],
            rows,
        )
    )
    save(
        "speedup",
        {
            "before": args.before,
            "connections": args.connections,
            "seconds_per_run": args.seconds,
            "rounds": args.rounds,
            "summary": summary,
            "runs": runs,
        },
    )


if __name__ == "__main__":
    main()
