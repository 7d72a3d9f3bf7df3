"""v2 gRPC against its floor: this service, KServe's gRPC and the least a server can do.

The same windows (``bench-peers``'s, pre-serialised, ``benchmarks.grpc_load`` at c=8 on
the load CPU) go to three servers pinned to the same CPU: ``gnet serve``, KServe's own
gRPC server (``peers/kserve_onnx.py``, from ``bench-peers``'s venv) and
``peers/bare_grpc.py`` — grpcio's asyncio server parsing the request, running
onnxruntime and answering, with no checks, limits, logs or metrics. Rounds alternate
the order, so the servers share whatever else the machine does; each server's rate as a
share of the floor, and the ratio to KServe, are printed per round and saved.

    .venv/bin/python -m benchmarks.grpc_floor --rounds 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import grpc

from benchmarks import peer_servers, processes
from benchmarks.common import build_store, guard, load_inputs, save
from benchmarks.grpc_ab import alternating_rounds, round_arguments
from benchmarks.peers import SERVER_CPU, THREADS, onnx_files, write_files
from benchmarks.server import Server
from benchmarks.v2_bodies import windows

BARE = Path(__file__).with_name("peers") / "bare_grpc.py"


def wait_ready(address: str, process: Any, seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the bare gRPC server exited ({process.returncode})")
        with grpc.insecure_channel(address) as channel:
            try:
                grpc.channel_ready_future(channel).result(timeout=1)
                return
            except grpc.FutureTimeoutError:
                continue
    raise RuntimeError(f"the bare gRPC server is not up at {address}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    round_arguments(parser, rounds=3, name="grpc_floor")
    args = parser.parse_args()
    at_start = guard(args.force)
    store = build_store()
    files = write_files(store, windows(store, "maniac", load_inputs().maniac_bodies))
    requests = files["v2-grpc"]
    onnx = onnx_files(store)
    port = peer_servers.free_port()
    bare_command = [sys.executable, str(BARE), f"--port={port}"]
    bare_command += [f"--onnx={name}={path}" for name, path in onnx.items()]
    bare = processes.start(["taskset", "-c", SERVER_CPU, *bare_command])
    try:
        wait_ready(f"127.0.0.1:{port}", bare)
        with (
            Server(
                store, "grpc-floor", cpus=SERVER_CPU, ort_threads=str(THREADS), grpc_port="0"
            ) as gnet,
            peer_servers.kserve(onnx, THREADS, SERVER_CPU) as kserve,
        ):
            if gnet.grpc_port is None or kserve.grpc_port is None:
                raise SystemExit("a server without gRPC")
            ports = {"gnet": gnet.grpc_port, "kserve": kserve.grpc_port, "bare": port}
            rounds: list[dict[str, Any]] = []
            each = alternating_rounds(ports, requests, args.connections, args.seconds, args.rounds)
            for k, figures in enumerate(each):
                got: dict[str, Any] = dict(figures)
                rate = {who: got[who]["requests_per_s"] for who in ports}
                got["gnet_over_kserve"] = rate["gnet"] / rate["kserve"]
                got["gnet_over_bare"] = rate["gnet"] / rate["bare"]
                got["kserve_over_bare"] = rate["kserve"] / rate["bare"]
                rounds.append(got)
                print(
                    f"round {k + 1}: "
                    + ", ".join(
                        f"{who} {rate[who]:.0f} req/s (p99 {got[who]['p99_ms']:.1f} ms)"
                        for who in ports
                    )
                    + f"; gnet/kserve {got['gnet_over_kserve']:.2f}, gnet/bare "
                    f"{got['gnet_over_bare']:.2f}, kserve/bare {got['kserve_over_bare']:.2f}",
                    flush=True,
                )
    finally:
        processes.stop(bare)
    medians = {
        key: statistics.median(r[key] for r in rounds)
        for key in ("gnet_over_kserve", "gnet_over_bare", "kserve_over_bare")
    }
    load = at_start.get("load_average_1m")
    print(f"medians over {len(rounds)} rounds: {medians}; load at start {load}")
    save(
        args.name,
        {
            "connections": args.connections,
            "seconds": args.seconds,
            "load_at_start": at_start,
            "rounds": rounds,
            "medians": medians,
        },
        at_start,
    )


if __name__ == "__main__":
    main()
