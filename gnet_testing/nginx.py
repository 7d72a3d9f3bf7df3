"""Debian's nginx in front of replicas, for the tests: the shipped ``gnet.conf``, 127.0.0.1 only.

``deploy/nginx/gnet.conf.template`` rendered by ``deploy/nginx/render.py`` for
the replicas' ports is included, unchanged, in a minimal main configuration
of a throwaway folder (pid, temp folders, error log on stderr), so the tests
exercise the shipped routing: least-connections balancing with retries on
another replica, and sequences hashed to one replica. Request bodies are
buffered in memory (1 MiB, the service's default body limit), so the
workers never need to write into the folder whatever user they run as.
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import time
from pathlib import Path

import httpx

from gnet_testing.deploy import renderer
from gnet_testing.seaweedfs import free_ports

MAIN = """\
daemon off;
worker_processes 1;
pid {folder}/nginx.pid;
error_log stderr warn;
events {{ worker_connections 1024; }}
http {{
    access_log off;
    client_body_buffer_size 1m;
    client_max_body_size 2m;
    client_body_temp_path {folder}/body;
    proxy_temp_path {folder}/proxy;
    fastcgi_temp_path {folder}/fastcgi;
    uwsgi_temp_path {folder}/uwsgi;
    scgi_temp_path {folder}/scgi;
    include {folder}/gnet.conf;
}}
"""


def nginx_binary() -> str:
    found = shutil.which("nginx") or shutil.which("nginx", path="/usr/sbin:/sbin")
    if not found:
        raise RuntimeError("nginx is missing: apt-get install -y nginx (make test does)")
    return found


def write_config(folder: Path, listen: str, servers: list[str]) -> Path:
    """The main configuration including ``gnet.conf`` rendered for ``servers``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "gnet.conf").write_text(renderer("nginx").render(listen, servers))
    main = folder / "nginx.conf"
    main.write_text(MAIN.format(folder=folder))
    return main


def check(config: Path) -> subprocess.CompletedProcess[str]:
    """``nginx -t`` of a main configuration (``-e stderr``: no default log is opened)."""
    return subprocess.run(
        [nginx_binary(), "-t", "-e", "stderr", "-p", str(config.parent), "-c", str(config)],
        capture_output=True,
        text=True,
        timeout=30,
    )


class Nginx:
    """nginx in the foreground on a free 127.0.0.1 port; its error log lines are collected."""

    def __init__(self, folder: Path, servers: list[str]) -> None:
        self.port = free_ports(1)[0]
        self.url = f"http://127.0.0.1:{self.port}"
        self.config = write_config(folder, f"127.0.0.1:{self.port}", servers)
        checked = check(self.config)
        if checked.returncode != 0:
            raise RuntimeError(f"nginx -t refused the configuration:\n{checked.stderr}")
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            [nginx_binary(), "-e", "stderr", "-p", str(folder), "-c", str(self.config)],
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
        raise AssertionError("nginx never routed to a ready replica:\n" + "\n".join(self.lines))

    def wait_for_line(self, text: str, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if text in line:
                    return line
            time.sleep(0.05)
        raise AssertionError(f"nginx never logged {text!r}:\n" + "\n".join(self.lines[-30:]))

    def stop(self) -> None:
        """SIGTERM: nginx's fast shutdown, master and worker."""
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
