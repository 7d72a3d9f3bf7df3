"""Where a request's time goes: py-spy samples of ``gnet serve`` under load at c=8.

For each route — ``/predict``, the echo route, v2 infer (a windowed model's
tensors, as JSON) and a sequence step (eight WebSocket streams of real test
demos, one keyframe a message) — 8 clients stay busy (wrk, or the stream
driver) while ``py-spy record`` samples every thread of the server (raw
collapsed stacks, saved under ``benchmarks/.work``). ``--store`` profiles
another store's ``maniac`` (the model ``make run`` publishes, say); v2 infer is
profiled only for a windowed model, whose inputs are graph tensors. Each sample is put in the first
category whose marker appears in its stack, innermost frame first, so the
model's share of a loaded request can be read off (``model`` = onnxruntime,
``featurize`` = the numpy featurization). Samples from idle threads are not
recorded (py-spy's default), so shares are of busy CPU time in the server.
"""

from __future__ import annotations

import argparse
import collections
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks import processes
from benchmarks.common import WORK, build_store, guard, load_inputs, save, table
from benchmarks.http_load import WRK_SCRIPT, write_bodies
from benchmarks.server import Server
from benchmarks.speedup import checkout
from benchmarks.v2_bodies import windows, write_forms
from model_store import ModelStore

RECORDS = Path(__file__).with_name("wrk") / "records.lua"

# (category, markers): a sample goes to the first category with a marker in its stack.
CATEGORIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    # Innermost frames of threads that wait (a pool thread for work, the loop in
    # epoll); under uvloop the loop's own socket I/O is in C and lands here too.
    ("waiting / loop in C", ("Condition.wait", "EpollSelector.select", "Runner.run (")),
    ("model (onnxruntime)", ("onnxruntime",)),
    ("featurize", ("featurize.py", "batch_graphs", "scene_graph/chain")),
    ("sequence engine + state tokens", ("sequences/", "cryptography")),
    ("results → response model", ("schemas.py",)),
    ("logging", ("logging/", "logs.py")),
    ("metrics", ("prometheus_client",)),
    ("JSON parse + validation", ("pydantic", "json/", "_validate", "request_body_to_args")),
    ("response serialisation", ("serialize_response", "jsonable_encoder", "render", "orjson")),
    ("worker-thread handoff", ("anyio/", "to_thread", "concurrent/futures", "threading.py")),
    ("HTTP parsing (uvicorn)", ("h11", "httptools", "uvicorn/protocols")),
    ("WebSocket protocol", ("websockets/", "wsproto")),
    ("routing + middleware", ("starlette", "fastapi", "middleware.py", "deps.py")),
    ("event loop", ("asyncio", "uvloop", "selectors")),
)


def categorise(path: Path) -> dict[str, float]:
    """Shares of samples per category (py-spy ``--format raw``: ``stack count`` lines)."""
    counts: collections.Counter[str] = collections.Counter()
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack:
            continue
        frames = stack.split(";")[::-1]  # innermost first
        category = "other"
        if any(m in frames[0] for m in CATEGORIES[0][1]):
            counts[CATEGORIES[0][0]] += int(count)
            continue
        for frame in frames:
            hit = next((c for c, marks in CATEGORIES if any(m in frame for m in marks)), None)
            if hit:
                category = hit
                break
        counts[category] += int(count)
    total = sum(counts.values())
    return {c: n / total for c, n in counts.most_common()}


def load_command(url: str, bodies: Path, seconds: int) -> list[str]:
    """8 busy clients for ``seconds``: wrk for a POST route, the stream driver for ws://."""
    if url.startswith("ws://"):
        return [sys.executable, "-m", "benchmarks.stream_driver", url, str(seconds)]
    script = RECORDS if bodies.suffix == ".records" else WRK_SCRIPT
    return ["wrk", "-t1", "-c8", f"-d{seconds}s", "-s", str(script), url, "--", str(bodies)]


def profile(server: Server, url: str, bodies: Path, seconds: int, out: Path) -> dict[str, float]:
    load = processes.start(load_command(url, bodies, seconds + 4), stdout=subprocess.DEVNULL)
    time.sleep(2)
    spy = Path(sys.executable).with_name("py-spy")
    subprocess.run(
        [str(spy), "record", "-p", str(server.pid), "-d", str(seconds), "-r", "200",
         "-f", "raw", "-o", str(out), "--nonblocking"],
        check=True,
        capture_output=True,
    )  # fmt: skip
    load.wait()
    return categorise(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, default=10)
    parser.add_argument("--name", default="profile", help="results/<name>.json")
    parser.add_argument("--setting", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--before", metavar="COMMIT", help="profile that commit's code (as speedup.py runs it)"
    )
    parser.add_argument("--store", type=Path, help="profile this store's maniac")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    if shutil.which("wrk") is None:
        sys.exit("wrk is not installed: apt-get install -y wrk")
    at_start = guard(args.force)
    store = args.store or build_store()
    bodies = write_bodies()
    routes = {"predict": bodies["predict"], "echo": bodies["predict"]}
    if ModelStore(store).load("maniac").manifest.family not in ("chain",):
        inputs = load_inputs()
        forms = write_forms(WORK / "profile-forms", windows(store, "maniac", inputs.maniac_bodies))
        routes["v2-infer"] = forms["v2-json"]
    routes["stream-step"] = Path("-")
    settings = dict(s.split("=", 1) for s in args.setting)
    shares: dict[str, Any] = {}
    old: dict[str, Any] = {}
    if args.before:
        tree, hide = checkout(args.before)
        old = {"tree": tree, "python_path": hide}
    with Server(
        store, log_name=f"server-{args.name}", bench_echo="true", **old, **settings
    ) as server:
        for route, file in routes.items():
            url = {
                "v2-infer": f"{server.url}/v2/models/maniac/infer",
                "stream-step": server.url.replace("http://", "ws://") + "/v1/models/maniac/stream",
            }.get(route, f"{server.url}/v1/models/maniac/{route}")
            out = WORK / f"{args.name}-{route}.txt"
            shares[route] = profile(server, url, file, args.seconds, out)
    names = list(dict.fromkeys(n for s in shares.values() for n in s))
    rows = [[n, *(f"{100 * shares[r].get(n, 0):.1f}" for r in shares)] for n in names]
    print(table(["where (py-spy samples, c=8)", *(f"{r} %" for r in shares)], rows))
    save(
        args.name,
        {
            "code": args.before or "HEAD",
            "store_family": ModelStore(store).load("maniac").manifest.family,
            "settings": settings,
            "seconds": args.seconds,
            "shares": shares,
            "table": table(["where (py-spy samples, c=8)", *(f"{r} %" for r in shares)], rows),
        },
        at_start,
    )


if __name__ == "__main__":
    main()
