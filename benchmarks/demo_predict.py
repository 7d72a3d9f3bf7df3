"""A whole MANIAC demo as one ``/predict``, against the echo route on the same bodies.

The bodies are the MANIAC demos of median length (15 keyframes; every split), each
sent whole as ``{"keyframes": [...]}``, as a client that holds a finished recording
asks what it showed. ``wrk -t1 -c8`` posts them in turn to ``/predict`` and to the
echo route (``GNET_BENCH_ECHO=true``: the same parse, validation, model lookup and
limits, no model), alternating route by route for ``--rounds`` rounds on one
server, so predict ÷ echo (the share of the stack's floor the model leaves) is a
ratio of adjacent runs. The mean over rounds is reported, each round saved.

``--store`` serves another store's ``maniac`` (the model ``make run`` publishes:
``benchmarks/.work/store-segments``); ``GNET_BENCH_SERVE_TREE`` another checkout.

    .venv/bin/python -m benchmarks.demo_predict --store benchmarks/.work/store-segments
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path
from typing import Any

from benchmarks.common import WORK, data_root, guard, save, table
from benchmarks.http_load import wrk
from benchmarks.server import Server

CONNECTIONS = 8


def median_demo_bodies() -> tuple[Path, int, int]:
    """A JSON-lines file of the demos of median length, that length, and how many."""
    from training.data.maniac import load_maniac

    demos = [d.sequence for split in load_maniac(data_root()).values() for d in split]
    length = int(statistics.median_low(len(d.keyframes) for d in demos))
    chosen = [d for d in demos if len(d.keyframes) == length]
    WORK.mkdir(parents=True, exist_ok=True)
    path = WORK / "bodies-median-demo.jsonl"
    lines = [
        json.dumps({"keyframes": d.model_dump(mode="json")["keyframes"]}, separators=(",", ":"))
        for d in chosen
    ]
    path.write_text("".join(line + "\n" for line in lines))
    return path, length, len(chosen)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", type=Path, required=True, help="a store holding maniac")
    parser.add_argument("--seconds", type=int, default=10, help="per wrk run")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--name", default="demo_predict", help="results/<name>.json")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    at_start = guard(args.force)
    bodies, length, count = median_demo_bodies()
    print(f"{count} demos of the median length, {length} keyframes", flush=True)
    rounds: list[dict[str, Any]] = []
    with Server(args.store.resolve(), log_name=f"server-{args.name}", bench_echo="true") as server:
        base = f"{server.url}/v1/models/maniac"
        for route in ("echo", "predict"):  # warm-up
            wrk(f"{base}/{route}", bodies, CONNECTIONS, 2)
        for _ in range(args.rounds):
            runs = {
                route: wrk(f"{base}/{route}", bodies, CONNECTIONS, args.seconds)
                for route in ("echo", "predict")
            }
            rounds.append(runs)
            print(
                "  ".join(
                    f"{route} {r['requests_per_s']:.1f} req/s p99 {r['p99_ms']:.1f} ms"
                    for route, r in runs.items()
                ),
                flush=True,
            )
        errors_logged = server.errors_logged()
    shares = [r["predict"]["requests_per_s"] / r["echo"]["requests_per_s"] for r in rounds]
    p99s = [r["predict"]["p99_ms"] / r["echo"]["p99_ms"] for r in rounds]

    def mean(route: str, key: str) -> float:
        return statistics.mean(r[route][key] for r in rounds)

    rows = [
        [
            route,
            f"{mean(route, 'requests_per_s'):.1f}",
            f"{mean(route, 'p50_ms'):.1f}",
            f"{mean(route, 'p99_ms'):.1f}",
            sum(r[route]["errors"] for r in rounds),
        ]
        for route in ("echo", "predict")
    ]
    print(table(["route", "requests/s", "p50 ms", "p99 ms", "errors"], rows))
    print(
        f"predict ÷ echo: {statistics.mean(shares):.3f} (rounds "
        f"{', '.join(f'{s:.3f}' for s in shares)}); p99 ratio {statistics.mean(p99s):.2f}"
    )
    save(
        args.name,
        {
            "store": str(args.store),
            "demo_keyframes": length,
            "demos": count,
            "connections": CONNECTIONS,
            "rounds": rounds,
            "predict_over_echo": shares,
            "predict_over_echo_mean": statistics.mean(shares),
            "p99_over_echo": p99s,
            "errors_logged": errors_logged,
        },
        at_start,
    )


if __name__ == "__main__":
    main()
