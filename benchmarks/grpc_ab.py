"""This tree's v2 gRPC against another checkout's, in one sitting: the A/B of a gRPC change.

Both servers serve the same store (the windowed GNet ``build_store`` publishes), pinned
to the same CPU; the load (``benchmarks.grpc_load``, the real windows of ``bench-peers``
as pre-serialised requests) runs on the other. Rounds alternate between the two servers,
so they share whatever else the machine does; the ratio of each round and their median
are printed and saved.

    .venv/bin/python -m benchmarks.grpc_ab --baseline-tree /tmp/s15/base --rounds 4
"""

from __future__ import annotations

import argparse
import os
import statistics
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from benchmarks.common import build_store, guard, load_inputs, save
from benchmarks.peers import SERVER_CPU, grpc_rate, write_files
from benchmarks.server import Server
from benchmarks.v2_bodies import windows


def round_arguments(parser: argparse.ArgumentParser, rounds: int, name: str) -> None:
    """The options of a benchmark of alternating gRPC rounds (this one, ``grpc_floor``)."""
    parser.add_argument("--rounds", type=int, default=rounds)
    parser.add_argument("--seconds", type=int, default=8)
    parser.add_argument("--connections", type=int, default=8)
    parser.add_argument("--name", default=name, help="results/<name>.json")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")


def alternating_rounds(
    ports: dict[str, int], requests: Path, connections: int, seconds: int, rounds: int
) -> Iterator[dict[str, dict[str, Any]]]:
    """Each round's figures, server by server, after a warm-up of each; the order of the
    servers is reversed every other round, so that they share whatever the machine does."""
    for port in ports.values():  # warm-up: connections, caches, lazy imports
        grpc_rate(f"127.0.0.1:{port}", requests, connections, 2)
    for k in range(rounds):
        order = list(ports) if k % 2 == 0 else list(reversed(ports))
        yield {
            who: grpc_rate(f"127.0.0.1:{ports[who]}", requests, connections, seconds)
            for who in order
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-tree", type=Path, required=True)
    round_arguments(parser, rounds=4, name="grpc_ab")
    args = parser.parse_args()
    at_start = guard(args.force)
    store = build_store()
    files = write_files(store, windows(store, "maniac", load_inputs().maniac_bodies))
    requests = files["v2-grpc"]
    env_tree = os.environ.pop("GNET_BENCH_SERVE_TREE", None)  # each server says its own tree
    try:
        with (
            Server(store, cpus=SERVER_CPU, log_name="grpc-ab-this") as this,
            Server(
                store, cpus=SERVER_CPU, log_name="grpc-ab-base", tree=args.baseline_tree
            ) as base,
        ):
            if this.grpc_port is None or base.grpc_port is None:
                raise SystemExit(f"a server without gRPC: {this.grpc_port}, {base.grpc_port}")
            ports = {"this": this.grpc_port, "baseline": base.grpc_port}
            rounds: list[dict[str, Any]] = []
            each = alternating_rounds(ports, requests, args.connections, args.seconds, args.rounds)
            for k, figures in enumerate(each):
                got: dict[str, Any] = dict(figures)
                got["ratio"] = got["this"]["requests_per_s"] / got["baseline"]["requests_per_s"]
                rounds.append(got)
                print(
                    f"round {k + 1}: this {got['this']['requests_per_s']:.0f} req/s "
                    f"(p99 {got['this']['p99_ms']:.1f} ms), baseline "
                    f"{got['baseline']['requests_per_s']:.0f} ({got['baseline']['p99_ms']:.1f}): "
                    f"{got['ratio']:.2f}x",
                    flush=True,
                )
    finally:
        if env_tree is not None:
            os.environ["GNET_BENCH_SERVE_TREE"] = env_tree
    median = statistics.median(r["ratio"] for r in rounds)
    load = at_start.get("load_average_1m")
    print(f"median ratio {median:.2f}x over {len(rounds)} rounds; load at start {load}")
    save(
        args.name,
        {
            "baseline_tree": str(args.baseline_tree),
            "connections": args.connections,
            "seconds": args.seconds,
            "load_at_start": at_start,
            "rounds": rounds,
            "median_ratio": median,
        },
        at_start,
    )


if __name__ == "__main__":
    main()
