"""Where a request's time goes: py-spy samples of ``gnet serve`` under wrk load.

For each route (``/predict``, the echo route) wrk keeps 8 connections busy
while ``py-spy record`` samples every thread of the server (raw collapsed
stacks, saved under ``benchmarks/.work``). Each sample is put in the first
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

from benchmarks.common import WORK, build_store, save, table
from benchmarks.http_load import WRK_SCRIPT, write_bodies
from benchmarks.server import Server
from benchmarks.speedup import checkout

# (category, markers): a sample goes to the first category with a marker in its stack.
CATEGORIES: tuple[tuple[str, tuple[str, ...]], ...] = (
    # Innermost frames of threads that wait (a pool thread for work, the loop in
    # epoll); under uvloop the loop's own socket I/O is in C and lands here too.
    ("waiting / loop in C", ("Condition.wait", "EpollSelector.select", "Runner.run (")),
    ("model (onnxruntime)", ("onnxruntime",)),
    ("featurize", ("featurize.py", "batch_graphs")),
    ("results → response model", ("schemas.py",)),
    ("logging", ("logging/", "logs.py")),
    ("metrics", ("prometheus_client",)),
    ("JSON parse + validation", ("pydantic", "json/", "_validate", "request_body_to_args")),
    ("response serialisation", ("serialize_response", "jsonable_encoder", "render", "orjson")),
    ("worker-thread handoff", ("anyio/", "to_thread", "concurrent/futures", "threading.py")),
    ("HTTP parsing (uvicorn)", ("h11", "httptools", "uvicorn/protocols")),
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


def profile(server: Server, url: str, bodies: Path, seconds: int, out: Path) -> dict[str, float]:
    load = subprocess.Popen(
        ["wrk", "-t1", "-c8", f"-d{seconds + 4}s", "-s", str(WRK_SCRIPT), url, "--", str(bodies)],
        stdout=subprocess.DEVNULL,
    )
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
    args = parser.parse_args()
    if shutil.which("wrk") is None:
        sys.exit("wrk is not installed: apt-get install -y wrk")
    store = build_store()
    bodies = write_bodies()
    settings = dict(s.split("=", 1) for s in args.setting)
    shares: dict[str, Any] = {}
    old: dict[str, Any] = {}
    if args.before:
        tree, hide = checkout(args.before)
        old = {"tree": tree, "python_path": hide}
    with Server(
        store, log_name=f"server-{args.name}", bench_echo="true", **old, **settings
    ) as server:
        for route in ("predict", "echo"):
            url = f"{server.url}/v1/models/maniac/{route}"
            out = WORK / f"{args.name}-{route}.txt"
            shares[route] = profile(server, url, bodies["predict"], args.seconds, out)
    names = list(dict.fromkeys([*shares["predict"], *shares["echo"]]))
    rows = [
        [n, f"{100 * shares['predict'].get(n, 0):.1f}", f"{100 * shares['echo'].get(n, 0):.1f}"]
        for n in names
    ]
    print(table(["where (py-spy samples, c=8)", "/predict %", "echo %"], rows))
    save(
        args.name,
        {
            "code": args.before or "HEAD",
            "settings": settings,
            "seconds": args.seconds,
            "shares": shares,
        },
    )


if __name__ == "__main__":
    main()
