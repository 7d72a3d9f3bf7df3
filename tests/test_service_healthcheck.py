"""``python -m service.healthcheck``, the container's HEALTHCHECK, against a real server."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from service.healthcheck import check, readyz_url
from service.settings import Settings
from tests.docker_support import free_port
from tests.service_fixtures import REPO, Server, server, trained_store

__all__ = ["server", "trained_store"]


def test_wildcard_binds_are_asked_on_loopback() -> None:
    assert readyz_url(Settings(host="0.0.0.0", port=8000)) == "http://127.0.0.1:8000/readyz"
    assert readyz_url(Settings(host="::", port=9)) == "http://[::1]:9/readyz"
    assert readyz_url(Settings(host="10.1.2.3", port=80)) == "http://10.1.2.3:80/readyz"


def _healthcheck(url: str) -> subprocess.CompletedProcess[str]:
    host, port = url.removeprefix("http://").rsplit(":", 1)
    env = {k: v for k, v in os.environ.items() if not k.startswith("GNET_")}
    env.update(GNET_HOST=host, GNET_PORT=port)
    return subprocess.run(
        [sys.executable, "-m", "service.healthcheck"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_exit_status_follows_readiness(server: Server, tmp_path: Path) -> None:
    ready = _healthcheck(server.url)
    assert ready.returncode == 0 and "ready" in ready.stdout, ready.stderr
    empty = Server(tmp_path / "empty-store", wait=False)
    try:
        not_ready = _healthcheck(empty.url)
        assert not_ready.returncode == 1
        assert "HTTP 503" in not_ready.stderr and "not_ready" in not_ready.stderr
    finally:
        empty.stop()


def test_nothing_listening_is_unhealthy_with_the_reason() -> None:
    ok, message = check(f"http://127.0.0.1:{free_port()}/readyz", timeout=2)
    assert not ok and "Connection refused" in message
