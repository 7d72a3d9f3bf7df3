"""granian against uvicorn: the same app (``service.app:create_app``, the same store and
settings), the echo route and ``/predict`` on the same real windows at c = 8 (issue 37).

``gnet serve`` runs uvicorn with httptools under the service's own connection guard
(``service/connection_guard.py``: header deadline and byte cap, body minimum rate, a
connection cap that still answers health). granian (Rust, its own HTTP stack) runs the
app through its lifespan; it has none of that guard, so it could only become the default
by rebuilding it. Both servers are pinned to CPU 0, as ``bench-peers`` pins every server,
and wrk to CPU 1; the rounds alternate which server goes first. granian lives in a folder
of its own (``benchmarks/.peers-venv/granian``, ``pip install --target``), never in
``.venv``. ``GRANIAN_ARGS`` adds options to its command line.

    python -m benchmarks.granian_trial [--rounds 2] [--seconds 8] [--name granian]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

from benchmarks.common import WORK, build_store, guard, save, table
from benchmarks.http_load import write_bodies, wrk
from benchmarks.peer_servers import VENVS, free_port
from benchmarks.processes import start, stop
from benchmarks.server import UNBOUNDED, Server

GRANIAN = "granian==2.8.10"
SERVER_CPU, LOAD_CPU = "0", "1"
ROUTES = ("echo", "predict")


def granian_folder() -> Path:
    """Where granian is installed (made on first use)."""
    folder = VENVS / "granian"
    stamp = folder / "installed.txt"
    if stamp.exists() and stamp.read_text() == GRANIAN:
        return folder
    print(f"installing {GRANIAN} into {folder} …", flush=True)
    done = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--target", str(folder), GRANIAN],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        sys.exit(f"pip install {GRANIAN} failed:\n{done.stderr[-3000:]}")
    stamp.write_text(GRANIAN)
    return folder


def _ready(url: str, deadline_s: float = 120) -> None:
    until = time.monotonic() + deadline_s
    while time.monotonic() < until:
        try:
            with urllib.request.urlopen(f"{url}/readyz", timeout=1):
                return
        except OSError:
            time.sleep(0.2)
    sys.exit(f"granian did not become ready at {url} (benchmarks/.work/granian-trial.log)")


def granian_server(store: Path, port: int) -> subprocess.Popen[Any]:
    """granian on the app, with the settings ``Server`` gives ``gnet serve``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("GNET_")}
    env.update(GNET_STORE=str(store), GNET_GRPC_PORT="0", GNET_BENCH_ECHO="true")
    env.update(GNET_MODELS="maniac", GNET_LOG_LEVEL="warning")
    env.update({f"GNET_{k.upper()}": v for k, v in UNBOUNDED.items()})
    env["PYTHONPATH"] = os.pathsep.join([str(granian_folder()), str(Path.cwd())])
    extra = os.environ.get("GRANIAN_ARGS", "").split()
    command = ["taskset", "-c", SERVER_CPU, sys.executable, "-m", "granian"]
    command += ["--interface", "asgi", "--factory", "--host", "127.0.0.1", "--port", str(port)]
    command += ["--workers", "1", "--loop", "uvloop", "--log-level", "warning", *extra]
    log = WORK / "granian-trial.log"
    return start(
        [*command, "service.app:create_app"],
        env=env,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--seconds", type=int, default=8)
    parser.add_argument("--name", default="granian")
    parser.add_argument("--force", action="store_true", help="save even on a loaded machine")
    args = parser.parse_args()
    at_start = guard(args.force)
    store = build_store()
    single = write_bodies()["predict"]
    runs: dict[str, list[dict[str, Any]]] = {"uvicorn": [], "granian": []}
    port = free_port()
    with Server(store, log_name="server-granian-trial", bench_echo="true", models="maniac") as app:
        subprocess.run(
            ["taskset", "-pc", SERVER_CPU, str(app.pid)], check=True, capture_output=True
        )
        other = granian_server(store, port)
        try:
            urls = {"uvicorn": app.url, "granian": f"http://127.0.0.1:{port}"}
            _ready(urls["granian"])
            for url in urls.values():  # warm-up
                wrk(f"{url}/v1/models/maniac/predict", single, 8, 2, cpus=LOAD_CPU)
            for r in range(args.rounds):
                for name in list(urls) if r % 2 == 0 else list(urls)[::-1]:
                    row = {
                        route: wrk(
                            f"{urls[name]}/v1/models/maniac/{route}",
                            single,
                            8,
                            args.seconds,
                            cpus=LOAD_CPU,
                        )
                        for route in ROUTES
                    }
                    runs[name].append(row)
                    print(
                        f"round {r + 1} {name}: "
                        + ", ".join(
                            f"{route} {row[route]['requests_per_s']:.0f} req/s "
                            f"p99 {row[route]['p99_ms']:.1f} ms"
                            for route in ROUTES
                        ),
                        flush=True,
                    )
        finally:
            stop(other)
    rows, ratios = [], {}
    for route in ROUTES:
        for name in runs:
            best = max(runs[name], key=lambda row: row[route]["requests_per_s"])[route]
            rows.append([route, name, f"{best['requests_per_s']:.0f}", f"{best['p99_ms']:.1f}"])
        ratios[f"{route}_granian_over_uvicorn"] = [
            g[route]["requests_per_s"] / u[route]["requests_per_s"]
            for g, u in zip(runs["granian"], runs["uvicorn"], strict=True)
        ]
    print(table(["route", "server", "req/s (better round)", "p99 ms"], rows))
    print({k: [round(x, 2) for x in v] for k, v in ratios.items()})
    extra = os.environ.get("GRANIAN_ARGS", "")
    save(args.name, {"runs": runs, "ratios": ratios, "granian_args": extra}, at_start)


if __name__ == "__main__":
    main()
