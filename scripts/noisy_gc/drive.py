"""The noisy neighbour's two phases once each (issue 37), with the server's collections
logged (``sitecustomize.py``) and, with ``spy``, py-spy's GIL samples of the abuser phase
in ``/tmp/noisy-spy.txt``; with ``PAIRS_JSON=FILE`` each run appends its record there:

    env PYTHONPATH=scripts/noisy_gc:. GCLOG=/tmp/gc [GCOFF=1 | GCTHRESH=700,10,100000] \
        .venv/bin/python scripts/noisy_gc/drive.py SECONDS [spy]
"""

import asyncio
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import build_store, load_inputs
from benchmarks.noisy_neighbour import heaviest_body, keys_file, phase, served_node_cap
from benchmarks.server import UNBOUNDED, Server
from service.settings import Settings

secs = float(sys.argv[1]) if len(sys.argv) > 1 else 10
load_at_start = float(Path("/proc/loadavg").read_text().split()[0])
spy = len(sys.argv) > 2 and sys.argv[2] == "spy"
store = build_store()
inputs = load_inputs()
shipped = Settings(store=str(store))
with tempfile.TemporaryDirectory() as scratch:
    keys, good, abuser_key = keys_file(Path(scratch))
    limits = {n: str(getattr(shipped, n)) for n in UNBOUNDED}
    limits["caller_bytes_per_s"] = str(2 * 2**20)
    heavy = heaviest_body(
        inputs.maniac_bodies[0], shipped.max_edges, shipped.max_body_bytes, served_node_cap(store)
    )
    body = json.dumps(heavy).encode()
    with Server(
        store, log_name="server-prof", api_keys_file=str(keys), models="maniac", **limits
    ) as server:
        asyncio.run(phase(server.url, good, inputs.maniac_bodies, 1.0, None))
        t0 = time.time()
        a = asyncio.run(phase(server.url, good, inputs.maniac_bodies, secs, None))
        t1 = time.time()
        spyp = None
        if spy:
            spyp = subprocess.Popen(
                [
                    ".venv/bin/py-spy",
                    "record",
                    "-p",
                    str(server.pid),
                    "-r",
                    "250",
                    "-f",
                    "raw",
                    "-o",
                    "/tmp/noisy-spy.txt",
                    "-d",
                    str(int(secs)),
                    "--threads",
                    "--gil",
                    "--nonblocking",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        b = asyncio.run(phase(server.url, good, inputs.maniac_bodies, secs, (abuser_key, body, 16)))
        t2 = time.time()
        if spyp:
            spyp.wait()
        time.sleep(2.5)
        pid = server.pid
    logged = Path(os.environ.get("GCLOG", "/nonexistent") + f".{pid}")
    none: dict = {"log": [], "objects": None, "threshold": None}
    g = json.loads(logged.read_text()) if logged.exists() else none

    def summ(lo, hi):
        out = {}
        for t, gen, d, _collected, _thread in g["log"]:
            if lo <= t < hi:
                o = out.setdefault(gen, [0, 0.0, 0.0])
                o[0] += 1
                o[1] += d
                o[2] = max(o[2], d)
        return {
            k: (v[0], round(1000 * v[1], 1), round(1000 * v[2], 1)) for k, v in sorted(out.items())
        }

    print("objects", g["objects"], "threshold", g["threshold"])
    print(
        "alone",
        {k: round(v, 1) if isinstance(v, float) else v for k, v in a.items()},
        "gc (n, total ms, max ms):",
        summ(t0, t1),
    )
    print(
        "abuser",
        {k: round(v, 1) if isinstance(v, float) else v for k, v in b.items()},
        "gc:",
        summ(t1, t2),
    )

if os.environ.get("PAIRS_JSON"):  # one record a run appended: the tree, the load, both phases
    record = {
        "tree": os.environ.get("GNET_BENCH_SERVE_TREE", "this"),
        "load_at_start": load_at_start,
    }
    record.update(alone=a, with_abuser=b)
    record["kept"] = b["requests_per_s"] / a["requests_per_s"]
    record["p99_ratio"] = b["p99_ms"] / a["p99_ms"]
    with open(os.environ["PAIRS_JSON"], "a") as out:
        out.write(json.dumps(record) + "\n")
