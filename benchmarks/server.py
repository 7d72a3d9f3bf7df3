"""``gnet serve`` as a deployment starts it, for the HTTP, footprint and soak benchmarks.

The server is the installed ``gnet`` command in its own process, listening on
127.0.0.1 only, its JSON logs written to a file under ``benchmarks/.work``
(a pipe nobody reads would stall it). Start-to-ready is timed from just
before the process is spawned to the first ``/readyz`` 200.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import TracebackType
from typing import Any

from benchmarks import processes
from benchmarks.common import REPO, STORE, WORK

GNET = Path(sys.executable).with_name("gnet")
# A checkout whose code every benchmark server runs instead of this tree's (the figures
# of a baseline taken while the work goes on here); recorded with the results.
SERVE_TREE = "GNET_BENCH_SERVE_TREE"


UNBOUNDED = {
    "max_inflight": "4096",
    "caller_max_inflight": "4096",
    "caller_max_sequences": "1000000",
    "caller_starts_per_s": "1000000",
    "caller_max_websockets": "4096",
    "caller_sequence_memory_mb": "4096",
}


class Server:
    """One ``gnet serve --port 0`` process; ``url``, ``pid`` and ``ready_s`` once started."""

    def __init__(
        self,
        store: Path | str = STORE,
        log_name: str = "server",
        tree: Path | None = None,
        python_path: str | None = None,
        cpus: str | None = None,
        ready_timeout_s: float = 90.0,
        **settings: str,
    ) -> None:
        """``tree``: serve another checkout's code (``python -m gnet_cli`` from there,
        ``python_path`` put in front of it), e.g. the code before a change. ``cpus``:
        pin the server to these CPUs (``taskset -c``), e.g. ``"0"``. The process is
        stopped however the benchmark ends (:mod:`benchmarks.processes`), and at once
        when it is not ready within ``ready_timeout_s``."""
        WORK.mkdir(parents=True, exist_ok=True)
        if tree is None and os.environ.get(SERVE_TREE):  # e.g. a baseline's code
            tree = Path(os.environ[SERVE_TREE])
        self.log_path = WORK / f"{log_name}.log"
        env = {k: v for k, v in os.environ.items() if not k.startswith("GNET_")}
        if not str(store).startswith(("s3://", "http://", "https://")):
            store = Path(store).resolve()  # the server may run in another tree's folder
        env.update(GNET_STORE=str(store), GNET_HOST="127.0.0.1", GNET_GRPC_PORT="0")
        # A load test is one caller (127.0.0.1) at up to 64 clients: the admission and
        # per-caller quotas of issue 18 would shed it, so they are lifted unless given.
        env.update({f"GNET_{k.upper()}": v for k, v in UNBOUNDED.items()})
        env.update({f"GNET_{k.upper()}": str(v) for k, v in settings.items()})
        command = [str(GNET), "serve", "--port", "0"]
        if tree is not None:
            command = [sys.executable, "-m", "gnet_cli", "serve", "--port", "0"]
            env["PYTHONPATH"] = os.pathsep.join(p for p in (python_path, str(tree)) if p)
        if cpus is not None:
            command = ["taskset", "-c", cpus, *command]
        self._log = self.log_path.open("w")
        started = time.perf_counter()
        self.proc = processes.start(
            command,
            cwd=tree or REPO,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        self.pid = self.proc.pid
        try:
            self.url = self._wait_listening(started + ready_timeout_s * 2 / 3)
            self._wait_ready(started + ready_timeout_s)
        except BaseException:  # never started for the benchmark: never left running
            self.stop()
            raise
        self.ready_s = time.perf_counter() - started

    def _lines(self) -> list[dict[str, Any]]:
        lines = []
        for raw in self.log_path.read_text().splitlines():
            try:
                lines.append(json.loads(raw))
            except ValueError:
                lines.append({"message": raw})
        return lines

    def _wait_listening(self, deadline: float) -> str:
        while time.perf_counter() < deadline:
            if self.proc.poll() is not None:
                break
            for line in self._lines():
                if line.get("event") == "listening":
                    self.grpc_port: int | None = line.get("grpc_port")  # when serving gRPC
                    return f"http://{line['host']}:{line['port']}"
            time.sleep(0.005)
        raise RuntimeError(f"gnet serve never listened; log {self.log_path}")

    def _wait_ready(self, deadline: float) -> None:
        while time.perf_counter() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"gnet serve exited; log {self.log_path}")
            try:
                with urllib.request.urlopen(f"{self.url}/readyz", timeout=2) as response:
                    if response.status == 200:
                        return
            except (urllib.error.URLError, ConnectionError):
                pass
            time.sleep(0.005)
        raise RuntimeError(f"gnet serve not ready in time; log {self.log_path}")

    def rss_mib(self) -> float:
        """Resident memory of the server process now (VmRSS)."""
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
        raise RuntimeError("no VmRSS")

    def errors_logged(self) -> int:
        """Log lines at level error: unhandled exceptions, failed loads."""
        return sum(1 for line in self._lines() if line.get("level") == "error")

    def stop(self) -> None:
        processes.stop(self.proc)
        self._log.close()

    def __enter__(self) -> Server:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
