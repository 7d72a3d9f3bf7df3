"""Against the servers a user would pick instead: the same ONNX model under MLServer and KServe.

All three speak the Open Inference Protocol v2, so the comparison is exact:
the same published ``model.onnx`` files (MANIAC and MSRC-9), the same
onnxruntime release and thread settings (one intra-op thread), the same real
MANIAC test windows as tensors, the same load. Every server is pinned to the
same one CPU (``taskset``), the load generator to the other; each is started
and stopped here and must return the probabilities of onnxruntime run
in-process (≤ 1e-5, every window of both models) before it is timed. This
service is measured on its v2 REST (JSON and binary tensor data), its v1
``/predict`` (scene graphs: parsing and featurization included) and its v2
gRPC when the service has it. wrk (``wrk/records.lua``) loads each at
concurrency 1, 8 and 32 for the same duration; the whole series runs twice,
interleaved (every server once per round at each concurrency).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import onnxruntime as ort

from benchmarks import peer_servers
from benchmarks.common import build_store, guard, load_inputs, save, table
from benchmarks.http_load import wrk
from benchmarks.peer_parity import check_parity, reference
from benchmarks.server import Server
from benchmarks.v2_bodies import Window, dumps, v2_binary, windows, write_forms, write_records
from model_store import ModelStore
from scene_graph import batch_graphs

CONCURRENCY = (1, 8, 32)
BATCH, BATCH_CONCURRENCY = 64, (1, 8)
SERVER_CPU, LOAD_CPU = "0", "1"
THREADS = 1  # onnxruntime intra-op threads, every server
RECORDS = Path(__file__).with_name("wrk") / "records.lua"
GRPC = importlib.util.find_spec("service.grpc") is not None  # the service's v2 gRPC, once it has it


def onnx_files(store: Path) -> dict[str, Path]:
    """Each model's default version's ``model.onnx`` (what every server loads)."""
    found = {name: ModelStore(store).load(name) for name in ("maniac", "msrc9")}
    return {name: f.file("model.onnx") for name, f in found.items()}


@dataclass(frozen=True)
class Target:
    """One timed series: a server, a payload form, where it goes, at which concurrencies."""

    server: str
    form: str
    url: str  # http://… for wrk; host:port for the gRPC client
    concurrency: tuple[int, ...] = CONCURRENCY


def targets(servers: dict[str, Any]) -> list[Target]:
    """Every timed series, this service's first."""
    gnet, v2 = servers["gnet"].url, "/v2/models/maniac/infer"
    chosen = [
        Target("gnet", "v2-json", gnet + v2),
        Target("gnet", "v2-binary", gnet + v2),
        Target("gnet", "v1", f"{gnet}/v1/models/maniac/predict"),
    ]
    if servers["gnet"].grpc_port:
        chosen.append(Target("gnet", "v2-grpc", f"127.0.0.1:{servers['gnet'].grpc_port}"))
    chosen += [Target(peer, "v2-json", servers[peer].url + v2) for peer in ("mlserver", "kserve")]
    if GRPC:  # the peers' own gRPC, for this service's gRPC to be compared with
        chosen += [
            Target(peer, "v2-grpc", f"127.0.0.1:{servers[peer].grpc_port}")
            for peer in ("mlserver", "kserve")
            if servers[peer].grpc_port
        ]
    # /predict's criterion: ≥ 50 % of the echo route (the same parse, no model) at c = 8.
    chosen.append(Target("gnet", "v1-echo", f"{gnet}/v1/models/maniac/echo", (8,)))
    # /predict/batch's criterion: 64 windows a request, over HTTP (graphs/s = 64 × req/s).
    chosen += [
        Target("gnet", "v1-batch64", f"{gnet}/v1/models/maniac/predict/batch", BATCH_CONCURRENCY),
        Target("gnet", "v2-binary64", gnet + v2, BATCH_CONCURRENCY),
    ]
    return chosen


def measure(target: Target, files: dict[str, Path], connections: int, seconds: int) -> dict:
    if target.form != "v2-grpc":
        return wrk(target.url, files[target.form], connections, seconds, RECORDS, LOAD_CPU)
    return grpc_rate(target.url, files["v2-grpc"], connections, seconds)


def grpc_rate(address: str, requests: Path, connections: int, seconds: int) -> dict[str, Any]:
    """``benchmarks.grpc_load`` on the load CPU against ``address`` (host:port): its figures."""
    command = [sys.executable, "-m", "benchmarks.grpc_load", "--target", address]
    command += ["--requests", str(requests), f"--connections={connections}"]
    done = subprocess.run(
        ["taskset", "-c", LOAD_CPU, *command, f"--seconds={seconds}"],
        capture_output=True,
        text=True,
        check=True,
    )
    line = next(x for x in done.stdout.splitlines() if x.startswith("GRPC_JSON "))
    return dict(json.loads(line.removeprefix("GRPC_JSON ")))


def run_series(
    chosen: list[Target], files: dict[str, Path], seconds: int, rounds: int
) -> tuple[list[dict[str, Any]], list[float]]:
    """Every target at every concurrency, ``rounds`` times, interleaved; and the load averages."""
    for target in chosen:  # warm-up: connections, caches, lazy imports
        measure(target, files, 8, 2)
    runs, loads = [], []
    for round_ in range(1, rounds + 1):
        for connections in CONCURRENCY:
            for target in chosen:
                if connections not in target.concurrency:
                    continue
                loads.append(os.getloadavg()[0])
                result = measure(target, files, connections, seconds)
                result.update(server=target.server, form=target.form, round=round_)
                if target.form.endswith("64"):
                    result["graphs_per_s"] = BATCH * result["requests_per_s"]
                runs.append(result)
                print(
                    f"  round {round_} c={connections:<3} {target.server:8} {target.form:11} "
                    f"{result['requests_per_s']:8.0f} req/s  p50 {result['p50_ms']:6.2f} ms  "
                    f"p99 {result['p99_ms']:6.2f} ms  errors {result['errors']}",
                    flush=True,
                )
    return runs, loads


def summarise(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (server, form, concurrency): the mean of the rounds, and the ratio to this service."""
    groups: dict[tuple[str, str, int], list[dict[str, Any]]] = {}
    for run in runs:
        groups.setdefault((run["server"], run["form"], run["connections"]), []).append(run)

    def mean(key: str, items: list[dict[str, Any]]) -> float:
        return statistics.fmean(r[key] for r in items)

    rows = []
    for (server, form, c), items in groups.items():
        base = groups[("gnet", "v2-json", c)]
        rows.append(
            {
                "server": server,
                "form": form,
                "connections": c,
                "requests_per_s": mean("requests_per_s", items),
                "p50_ms": mean("p50_ms", items),
                "p99_ms": mean("p99_ms", items),
                "errors": sum(r["errors"] for r in items),
                "per_round_requests_per_s": [r["requests_per_s"] for r in items],
                "over_gnet_v2_json": mean("requests_per_s", items) / mean("requests_per_s", base),
            }
        )
        if "graphs_per_s" in items[0]:
            rows[-1]["graphs_per_s"] = mean("graphs_per_s", items)
    return sorted(rows, key=lambda r: (r["connections"], r["server"] != "gnet"))


def criteria(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's targets at c = 8, and /predict/batch's graphs/s over HTTP."""
    at = {(r["server"], r["form"], r["connections"]): r for r in rows}
    peer = max(
        (at[("mlserver", "v2-json", 8)], at[("kserve", "v2-json", 8)]),
        key=lambda r: r["requests_per_s"],
    )
    out: dict[str, Any] = {
        "faster_peer": peer["server"],
        "faster_peer_requests_per_s": peer["requests_per_s"],
        "faster_peer_p99_ms": peer["p99_ms"],
    }
    for form in ("v2-json", "v2-binary", "v2-grpc", "v1"):
        ours = at.get(("gnet", form, 8))
        if ours is not None:
            out[f"gnet_{form}_over_faster_peer"] = ours["requests_per_s"] / peer["requests_per_s"]
            out[f"gnet_{form}_p99_lower"] = ours["p99_ms"] < peer["p99_ms"]
    grpc_peers = [at[(p, "v2-grpc", 8)] for p in ("mlserver", "kserve") if (p, "v2-grpc", 8) in at]
    ours = at.get(("gnet", "v2-grpc", 8))
    if grpc_peers and ours is not None:  # gRPC against the faster peer's gRPC
        faster = max(grpc_peers, key=lambda r: r["requests_per_s"])
        out["faster_grpc_peer"] = faster["server"]
        out["gnet_v2-grpc_over_faster_grpc_peer"] = (
            ours["requests_per_s"] / faster["requests_per_s"]
        )
        out["gnet_v2-grpc_p99_lower_than_grpc_peer"] = ours["p99_ms"] < faster["p99_ms"]
    predict, echo = at[("gnet", "v1", 8)], at[("gnet", "v1-echo", 8)]
    out["predict_over_echo_c8"] = predict["requests_per_s"] / echo["requests_per_s"]
    out["predict_p99_over_echo_p99_c8"] = predict["p99_ms"] / echo["p99_ms"]
    for form in ("v1-batch64", "v2-binary64"):
        out[f"{form}_graphs_per_s"] = max(
            at[("gnet", form, c)]["graphs_per_s"] for c in BATCH_CONCURRENCY
        )
    return out


FORMS = {
    "v2-json": "v2 REST, JSON",
    "v2-binary": "v2 REST, binary",
    "v2-grpc": "v2 gRPC (Python client)",
    "v1": "v1 /predict, scene graphs",
    "v1-echo": "v1 echo route (parse, no model)",
    "v1-batch64": "v1 /predict/batch, 64 windows",
    "v2-binary64": "v2 REST, binary, 64 windows",
}
NAMES = {"gnet": "this service", "mlserver": "MLServer 1.7.1", "kserve": "KServe 0.21.0"}


def markdown(rows: list[dict[str, Any]]) -> str:
    header = ["server", "payload", "c", "requests/s", "graphs/s", "p50 ms", "p99 ms", "errors"]
    return table(
        [*header, "÷ this service's v2 JSON"],
        (
            [
                NAMES[r["server"]],
                FORMS[r["form"]],
                r["connections"],
                f"{r['requests_per_s']:,.0f}",
                f"{r['graphs_per_s']:,.0f}" if "graphs_per_s" in r else "",
                f"{r['p50_ms']:.2f}",
                f"{r['p99_ms']:.2f}",
                r["errors"],
                f"{r['over_gnet_v2_json']:.2f}",
            ]
            for r in rows
        ),
    )


def write_files(store: Path, maniac: list[Window]) -> dict[str, Path]:
    """The record files wrk reads, and the gRPC client's requests."""
    folder = peer_servers.PEER_WORK
    files = write_forms(folder, maniac)
    files["v1-echo"] = files["v1"]
    groups = [
        maniac[(i + k) % len(maniac)] for i in range(0, len(maniac), 20) for k in range(BATCH)
    ]
    batches = [groups[i : i + BATCH] for i in range(0, len(groups), BATCH)]
    files["v1-batch64"] = write_records(
        folder / "v1-batch64.records",
        [(dumps({"instances": [w.body for w in b]}), 0, "application/json") for b in batches],
    )
    files["v2-binary64"] = write_records(
        folder / "v2-binary64.records",
        [
            (*v2_binary(batch_graphs([w.graph for w in b])), "application/octet-stream")
            for b in batches
        ],
    )
    if GRPC:
        from benchmarks.grpc_load import write_requests

        feeds = [w.graph.feeds() for w in maniac]
        files["v2-grpc"] = write_requests(folder / "v2-grpc.requests", "maniac", feeds)
    return files


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=10, help="per run")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--name", default="peers", help="results/<name>.json")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    at_start = guard(args.force)
    store = build_store()
    onnx = onnx_files(store)
    inputs = load_inputs()
    maniac = windows(store, "maniac", inputs.maniac_bodies)
    msrc9 = windows(store, "msrc9", inputs.msrc9_bodies)
    files = write_files(store, maniac)
    expected = {
        "maniac": reference(onnx["maniac"], maniac, THREADS),
        "msrc9": reference(onnx["msrc9"], msrc9, THREADS),
    }
    started: dict[str, Callable[[], Any]] = {
        "gnet": lambda: Server(
            # grpc_port 0: any free port (a setting the service ignores until it has gRPC)
            store,
            "server-peers",
            cpus=SERVER_CPU,
            ort_threads=str(THREADS),
            grpc_port="0",
            bench_echo="true",  # the echo route, for /predict's criterion
        ),
        "mlserver": lambda: peer_servers.mlserver(onnx, THREADS, SERVER_CPU),
        "kserve": lambda: peer_servers.kserve(onnx, THREADS, SERVER_CPU),
    }
    servers: dict[str, Any] = {}
    parity: dict[str, float] = {}
    try:
        for name, start in started.items():
            servers[name] = start()
            forms = ["v2-json", "v2-binary", "v1"] if name == "gnet" else ["v2-json"]
            grpc = GRPC and getattr(servers[name], "grpc_port", None)
            for form in forms + (["v2-grpc"] if grpc else []):
                url = servers[name].url
                if form == "v2-grpc":
                    url = f"127.0.0.1:{servers[name].grpc_port}"
                for model, chosen in (("maniac", maniac), ("msrc9", msrc9)):
                    worst = check_parity(url, form, model, chosen, expected[model])
                    parity[f"{name}/{form}/{model}"] = worst
                    print(f"parity {name} {form} {model}: max |Δp| {worst:.1e}", flush=True)
        runs, loads = run_series(targets(servers), files, args.seconds, args.rounds)
    finally:
        for server in servers.values():
            server.stop()
    rows = summarise(runs)
    print(markdown(rows))
    met = criteria(rows)
    print(json.dumps(met, indent=2))
    save(
        args.name,
        {
            "note": "one run, on a shared 2-core machine: compare ratios, not absolutes",
            "servers": {
                "mlserver": " ".join(peer_servers.PEERS["mlserver"]),
                "kserve": " ".join(peer_servers.PEERS["kserve"]),
                "onnxruntime": ort.__version__,
            },
            "cpus": {"servers": SERVER_CPU, "load_generator": LOAD_CPU},
            "onnxruntime_threads": THREADS,
            "seconds_per_run": args.seconds,
            "rounds": args.rounds,
            "windows": len(maniac),
            "parity_max_abs_diff": parity,
            "load_average_1m_during": {
                "min": min(loads),
                "max": max(loads),
                "mean": statistics.fmean(loads),
                "each_run": loads,
            },
            "runs": runs,
            "summary": rows,
            "criteria": met,
            "table": markdown(rows),
        },
        at_start,
    )


if __name__ == "__main__":
    main()
