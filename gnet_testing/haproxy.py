"""Debian's haproxy in front of replicas, for the tests: rendered config, 127.0.0.1 only.

The configuration is ``deploy/haproxy/haproxy.cfg.template`` rendered by
``deploy/haproxy/render.py`` for the replicas' ports — the same file the
compose stack uses, so the tests exercise the shipped routing, health
checks and retries.
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from pathlib import Path
from types import ModuleType

import httpx

from gnet_testing.deploy import renderer
from gnet_testing.seaweedfs import free_ports


def render_module() -> ModuleType:
    return renderer("haproxy")


def haproxy_binary() -> str:
    found = shutil.which("haproxy") or shutil.which("haproxy", path="/usr/sbin:/sbin")
    if not found:
        raise RuntimeError(
            "haproxy is missing: apt-get install -y haproxy (make test does, as root)"
        )
    return found


class Haproxy:
    """``haproxy -db`` (foreground) on a free 127.0.0.1 port; its log lines are collected."""

    def __init__(self, folder: Path, servers: list[str]) -> None:
        self.port = free_ports(1)[0]
        self.url = f"http://127.0.0.1:{self.port}"
        self.config = folder / "haproxy.cfg"
        self.config.write_text(render_module().render(f"127.0.0.1:{self.port}", servers))
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [haproxy_binary(), "-db", "-f", str(self.config)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_routing(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            assert self.proc.poll() is None, "\n".join(self.lines[-20:])
            try:
                if httpx.get(f"{self.url}/v2/health/ready", timeout=5).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise AssertionError("haproxy never routed to a ready replica:\n" + "\n".join(self.lines))

    def wait_for_line(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if text in line:
                    return line
            time.sleep(0.05)
        raise AssertionError(f"haproxy never logged {text!r}:\n" + "\n".join(self.lines[-30:]))

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
