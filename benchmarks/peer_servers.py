"""The peers of ``benchmarks/peers.py``: MLServer and KServe, installed and run as a user would.

Each peer gets a virtual environment of its own under ``benchmarks/.peers-venv``
(git-ignored, never the project's ``.venv``, never touched by CI), made once
and kept while its requirements stay the same: the pinned peer and the very
onnxruntime version the service runs, so every server runs the model in the
same onnxruntime. The runtimes are the small files in ``benchmarks/peers/``;
each server is one process on 127.0.0.1 pinned to the CPUs it is given, its
log in a file under ``benchmarks/.work/peers``.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from importlib.metadata import version
from pathlib import Path
from types import TracebackType

from benchmarks import processes
from benchmarks.common import BENCH, WORK

VENVS = BENCH / ".peers-venv"
RUNTIMES = BENCH / "peers"
PEER_WORK = WORK / "peers"
# The releases measured (PyPI's newest when this was written: `pip index versions`).
# MLServer 1.7.1's inference-pool workers call asyncio.get_event_loop() before
# setting a loop, which uvloop ≥ 0.22 refuses ("There is no current event loop"):
# every worker dies and no model loads, so its venv keeps the uvloop before that.
PEERS = {"mlserver": ["mlserver==1.7.1", "uvloop<0.22"], "kserve": ["kserve==0.21.0"]}


def peer_python(peer: str) -> Path:
    """The peer's own Python, its venv made (or remade, when the pins changed) first."""
    venv = VENVS / peer
    python = venv / "bin" / "python"
    wanted = [*PEERS[peer], f"onnxruntime=={version('onnxruntime')}"]
    stamp = venv / "installed.json"
    if python.exists() and stamp.exists() and json.loads(stamp.read_text()) == wanted:
        return python
    print(f"installing {' '.join(wanted)} into {venv} …", flush=True)
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
    done = subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", *wanted], capture_output=True, text=True
    )
    if done.returncode != 0:
        sys.exit(f"pip install {' '.join(wanted)} failed:\n{done.stderr[-3000:]}")
    stamp.write_text(json.dumps(wanted))
    return python


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class PeerProcess:
    """One server process, pinned with ``taskset``; ready once ``ready_path`` answers 200."""

    def __init__(
        self,
        name: str,
        command: list[str],
        port: int,
        ready_paths: list[str],
        cpus: str,
        env: dict[str, str] | None = None,
        cwd: Path | None = None,
        grpc_port: int | None = None,
    ) -> None:
        PEER_WORK.mkdir(parents=True, exist_ok=True)
        self.name = name
        self.url = f"http://127.0.0.1:{port}"
        self.grpc_port = grpc_port  # its v2 gRPC server, when it serves one
        self.log_path = PEER_WORK / f"{name}.log"
        self._log = self.log_path.open("w")
        self.proc = processes.start(
            ["taskset", "-c", cpus, *command],
            cwd=cwd,
            env={**os.environ, **(env or {})},
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )
        self.pid = self.proc.pid
        deadline = time.monotonic() + 180
        try:
            for path in ready_paths:
                self._wait(path, deadline)
        except BaseException:  # never ready for the benchmark: never left running
            self.stop()
            raise

    def _wait(self, path: str, deadline: float) -> None:
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.name} exited; log {self.log_path}")
            try:
                with urllib.request.urlopen(self.url + path, timeout=2) as response:
                    if response.status == 200:
                        return
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            time.sleep(0.05)
        raise RuntimeError(f"{self.name} not ready at {path} in time; log {self.log_path}")

    def stop(self) -> None:
        processes.stop(self.proc, grace_s=20)
        self._log.close()

    def __enter__(self) -> PeerProcess:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def mlserver(
    models: dict[str, Path], threads: int, cpus: str, parallel_workers: int | None = None
) -> PeerProcess:
    """``mlserver start`` on a folder of ``model-settings.json`` files (custom runtime);
    ``parallel_workers`` as MLServer's setting (None: its default, one inference process)."""
    python = peer_python("mlserver")
    folder = PEER_WORK / f"mlserver-models-{parallel_workers}"
    port, grpc_port = free_port(), free_port()
    settings: dict[str, object] = {
        "http_port": port,
        "grpc_port": grpc_port,
        "metrics_port": free_port(),
        "host": "127.0.0.1",
        "load_models_at_startup": True,
    }
    if parallel_workers is not None:
        settings["parallel_workers"] = parallel_workers
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "settings.json").write_text(json.dumps(settings, indent=2))
    for name, onnx in models.items():
        (folder / name).mkdir(exist_ok=True)
        model_settings = {
            "name": name,
            "implementation": "mlserver_onnx.OnnxRuntime",
            "parameters": {"uri": str(onnx), "extra": {"threads": threads}},
        }
        (folder / name / "model-settings.json").write_text(json.dumps(model_settings, indent=2))
    return PeerProcess(
        f"mlserver-{parallel_workers}",
        [str(python.with_name("mlserver")), "start", str(folder)],
        port,
        [f"/v2/models/{name}/ready" for name in models],
        cpus,
        env={"PYTHONPATH": str(RUNTIMES)},
        grpc_port=grpc_port,
    )


def kserve(models: dict[str, Path], threads: int, cpus: str) -> PeerProcess:
    """``kserve_onnx.py``: ``kserve.ModelServer`` with one ``kserve.Model`` per model."""
    python = peer_python("kserve")
    port, grpc_port = free_port(), free_port()
    onnx = [f"--onnx={name}={path}" for name, path in models.items()]
    command = [str(python), str(RUNTIMES / "kserve_onnx.py"), *onnx, f"--threads={threads}"]
    command += [f"--http_port={port}", f"--grpc_port={grpc_port}"]
    ready = [f"/v2/models/{name}/ready" for name in models]
    return PeerProcess("kserve", command, port, ready, cpus, grpc_port=grpc_port)
