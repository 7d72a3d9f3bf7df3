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
import json
import os
import statistics
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from benchmarks import peer_servers
from benchmarks.common import build_store, load_inputs, save, table
from benchmarks.http_load import wrk
from benchmarks.server import Server
from benchmarks.v2_bodies import Window, v2_binary, v2_json, windows, write_forms
from model_store import ModelStore

CONCURRENCY = (1, 8, 32)
SERVER_CPU, LOAD_CPU = "0", "1"
THREADS = 1  # onnxruntime intra-op threads, every server
RECORDS = Path(__file__).with_name("wrk") / "records.lua"
TOLERANCE = 1e-5
OUTPUTS = ("recognition_probs", "prediction_probs")


def onnx_files(store: Path) -> dict[str, Path]:
    """Each model's default version's ``model.onnx`` (what every server loads)."""
    found = {name: ModelStore(store).load(name) for name in ("maniac", "msrc9")}
    return {name: f.file("model.onnx") for name, f in found.items()}


def reference(onnx: Path, chosen: list[Window]) -> list[dict[str, np.ndarray]]:
    options = ort.SessionOptions()
    options.intra_op_num_threads = THREADS
    session = ort.InferenceSession(str(onnx), options, providers=["CPUExecutionProvider"])
    names = [o.name for o in session.get_outputs()]
    return [dict(zip(names, session.run(names, w.graph.feeds()), strict=True)) for w in chosen]


def _post(url: str, body: bytes, headers: dict[str, str]) -> Any:
    request = urllib.request.Request(url, body, headers)
    with urllib.request.urlopen(request, timeout=30) as response:
        return json.loads(response.read())


def _v2_probabilities(answer: dict[str, Any]) -> dict[str, np.ndarray]:
    return {o["name"]: np.asarray(o["data"], dtype=np.float64) for o in answer["outputs"]}


def check_parity(
    url: str, form: str, name: str, chosen: list[Window], expected: list[Any]
) -> float:
    """The largest |Δp| against in-process onnxruntime over every window; fails above 1e-5."""
    worst = 0.0
    for window, want in zip(chosen, expected, strict=True):
        if form == "v1":
            body = json.dumps(window.body).encode()
            answer = _post(
                f"{url}/v1/models/{name}/predict", body, {"Content-Type": "application/json"}
            )
            got = {
                f"{head}_probs": np.asarray(list(answer[head]["probabilities"].values()))
                for head in ("recognition", "prediction")
                if answer.get(head)
            }
        elif form == "v2-binary":
            raw, length = v2_binary(window.graph)
            headers = {
                "Content-Type": "application/octet-stream",
                "Inference-Header-Content-Length": str(length),
            }
            got = _v2_probabilities(_post(f"{url}/v2/models/{name}/infer", raw, headers))
        else:
            body = json.dumps(v2_json(window.graph)).encode()
            headers = {"Content-Type": "application/json"}
            got = _v2_probabilities(_post(f"{url}/v2/models/{name}/infer", body, headers))
        for output, array in want.items():
            if output not in got:
                raise SystemExit(f"{url} ({form}, {name}) answered without {output}")
            worst = max(worst, float(np.abs(got[output] - array.ravel()).max()))
    if worst > TOLERANCE:
        raise SystemExit(f"{url} ({form}, {name}): max |Δp| {worst:.2e} > {TOLERANCE}")
    return worst


def _targets(servers: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(server, form, url) of every timed series, this service first."""
    gnet, v2 = servers["gnet"].url, "/v2/models/maniac/infer"
    targets = [
        ("gnet", "v2-json", gnet + v2),
        ("gnet", "v2-binary", gnet + v2),
        ("gnet", "v1", f"{gnet}/v1/models/maniac/predict"),
    ]
    targets += [(peer, "v2-json", servers[peer].url + v2) for peer in ("mlserver", "kserve")]
    return targets


def run_series(
    targets: list[tuple[str, str, str]], files: dict[str, Path], seconds: int, rounds: int
) -> list[dict[str, Any]]:
    loads = []
    for _server, form, url in targets:  # warm-up: connections, caches, lazy imports
        wrk(url, files[form], 8, 2, script=RECORDS, cpus=LOAD_CPU)
    runs = []
    for round_ in range(1, rounds + 1):
        for connections in CONCURRENCY:
            for server, form, url in targets:
                loads.append(os.getloadavg()[0])
                result = wrk(url, files[form], connections, seconds, script=RECORDS, cpus=LOAD_CPU)
                result.update(server=server, form=form, round=round_)
                runs.append(result)
                print(
                    f"  round {round_} c={connections:<3} {server:8} {form:9} "
                    f"{result['requests_per_s']:8.0f} req/s  p50 {result['p50_ms']:6.2f} ms  "
                    f"p99 {result['p99_ms']:6.2f} ms  errors {result['errors']}",
                    flush=True,
                )
    runs_load = {"load_average_1m_during": loads}
    return [*runs, runs_load]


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
    return sorted(rows, key=lambda r: (r["connections"], r["server"] != "gnet"))


def criteria(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's two targets, at c = 8."""
    at8 = {(r["server"], r["form"]): r for r in rows if r["connections"] == 8}
    peer = max(
        (at8[("mlserver", "v2-json")], at8[("kserve", "v2-json")]),
        key=lambda r: r["requests_per_s"],
    )
    out: dict[str, Any] = {"faster_peer": peer["server"]}
    for form in ("v2-json", "v2-binary"):
        ours = at8[("gnet", form)]
        out[f"gnet_{form}_over_faster_peer"] = ours["requests_per_s"] / peer["requests_per_s"]
        out[f"gnet_{form}_p99_lower"] = ours["p99_ms"] < peer["p99_ms"]
    out["gnet_v1_over_faster_peer_v2"] = (
        at8[("gnet", "v1")]["requests_per_s"] / peer["requests_per_s"]
    )
    return out


def markdown(rows: list[dict[str, Any]]) -> str:
    forms = {
        "v2-json": "v2 REST, JSON",
        "v2-binary": "v2 REST, binary",
        "v1": "v1 /predict, scene graphs",
    }
    names = {"gnet": "this service", "mlserver": "MLServer 1.7.1", "kserve": "KServe 0.21.0"}
    return table(
        [
            "server",
            "payload",
            "connections",
            "requests/s",
            "p50 ms",
            "p99 ms",
            "errors",
            "÷ this service's v2 JSON",
        ],
        (
            [
                names[r["server"]],
                forms[r["form"]],
                r["connections"],
                f"{r['requests_per_s']:,.0f}",
                f"{r['p50_ms']:.2f}",
                f"{r['p99_ms']:.2f}",
                r["errors"],
                f"{r['over_gnet_v2_json']:.2f}",
            ]
            for r in rows
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=10, help="per wrk run")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--name", default="peers", help="results/<name>.json")
    args = parser.parse_args()
    store = build_store()
    onnx = onnx_files(store)
    inputs = load_inputs()
    maniac = windows(store, "maniac", inputs.maniac_bodies)
    msrc9 = windows(store, "msrc9", inputs.msrc9_bodies)
    files = write_forms(peer_servers.PEER_WORK, maniac)
    expected = {
        "maniac": reference(onnx["maniac"], maniac),
        "msrc9": reference(onnx["msrc9"], msrc9),
    }
    started: dict[str, Callable[[], Any]] = {
        "gnet": lambda: Server(
            store, log_name="server-peers", cpus=SERVER_CPU, ort_threads=str(THREADS)
        ),
        "mlserver": lambda: peer_servers.mlserver(onnx, THREADS, SERVER_CPU),
        "kserve": lambda: peer_servers.kserve(onnx, THREADS, SERVER_CPU),
    }
    servers: dict[str, Any] = {}
    parity: dict[str, float] = {}
    try:
        for name, start in started.items():
            servers[name] = start()
            forms = ("v2-json", "v2-binary", "v1") if name == "gnet" else ("v2-json",)
            for form in forms:
                for model, chosen in (("maniac", maniac), ("msrc9", msrc9)):
                    worst = check_parity(servers[name].url, form, model, chosen, expected[model])
                    parity[f"{name}/{form}/{model}"] = worst
                    print(f"parity {name} {form} {model}: max |Δp| {worst:.1e}", flush=True)
        runs = run_series(_targets(servers), files, args.seconds, args.rounds)
    finally:
        for server in servers.values():
            server.stop()
    loads = runs.pop()["load_average_1m_during"]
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
            "cpus": {"servers": SERVER_CPU, "wrk": LOAD_CPU},
            "onnxruntime_threads": THREADS,
            "seconds_per_run": args.seconds,
            "rounds": args.rounds,
            "windows": len(maniac),
            "parity_max_abs_diff": parity,
            "load_average_1m_during": {
                "min": min(loads),
                "max": max(loads),
                "mean": statistics.fmean(loads),
            },
            "runs": runs,
            "summary": rows,
            "criteria": met,
            "table": markdown(rows),
            "measured_in": time.strftime("%H:%M UTC", time.gmtime()),
        },
    )


if __name__ == "__main__":
    main()
