"""``scripts/ensure-debian-packages``: what ``make test`` runs before anything else.

The script is run for real with a PATH of its own: fake ``id`` and ``apt-get``
stand in for root and for Debian, so every branch (nothing missing, not root,
no apt-get, installing) is tested as any user, with nothing installed.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "ensure-debian-packages"
ABSENT = "gnet-absent-tool"  # a command no machine has


def fake(folder: Path, name: str, body: str) -> None:
    path = folder / name
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(0o755)


def run(path: Path, *specs: str) -> subprocess.CompletedProcess[str]:
    # The timeout is the bound (stop within 10 s, not 31 minutes in) and a hang
    # guard; the script itself runs a handful of shell builtins and never waits.
    return subprocess.run(
        ["/bin/sh", str(SCRIPT), *specs],
        env={"PATH": str(path), "HOME": os.environ.get("HOME", "/")},
        capture_output=True,
        text=True,
        timeout=10,
    )


def test_nothing_missing_installs_nothing(tmp_path: Path) -> None:
    fake(tmp_path, "haproxy", "exit 0")
    fake(tmp_path, "apt-get", f"echo called >> {tmp_path / 'apt.log'}")
    fake(tmp_path, "id", "echo 0")
    done = run(tmp_path, "haproxy")
    assert done.returncode == 0, done.stderr
    assert not (tmp_path / "apt.log").exists()


def test_without_root_it_stops_at_once_with_one_line_naming_the_packages(tmp_path: Path) -> None:
    fake(tmp_path, "apt-get", f"echo called >> {tmp_path / 'apt.log'}")
    fake(tmp_path, "id", "echo 1000")
    done = run(tmp_path, f"{ABSENT}:gnet-absent-pkg", f"{ABSENT}2")
    assert done.returncode == 1
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert "gnet-absent-pkg gnet-absent-tool2" in lines[0] and "root" in lines[0]
    assert not (tmp_path / "apt.log").exists()


def test_without_apt_get_it_stops_with_one_line(tmp_path: Path) -> None:
    fake(tmp_path, "id", "echo 0")
    done = run(tmp_path, f"{ABSENT}:gnet-absent-pkg")
    assert done.returncode == 1
    (line,) = done.stderr.splitlines()
    assert "gnet-absent-pkg" in line and "apt-get" in line


def test_as_root_it_updates_once_then_installs_only_the_missing(tmp_path: Path) -> None:
    log = tmp_path / "apt.log"
    fake(tmp_path, "apt-get", f'echo "$DEBIAN_FRONTEND $*" >> {log}')
    fake(tmp_path, "id", "echo 0")
    fake(tmp_path, "present", "exit 0")
    done = run(tmp_path, "present:present-pkg", f"{ABSENT}:gnet-absent-pkg", "other-absent")
    assert done.returncode == 0, done.stderr
    assert log.read_text().splitlines() == [
        "noninteractive update -qq",
        "noninteractive install -y -qq gnet-absent-pkg other-absent",
    ]


def test_a_failed_install_fails_the_target(tmp_path: Path) -> None:
    fake(tmp_path, "apt-get", 'case "$1" in update) exit 0;; *) exit 100;; esac')
    fake(tmp_path, "id", "echo 0")
    done = run(tmp_path, ABSENT)
    assert done.returncode == 100


def test_make_test_and_ci_call_it_and_ci_runs_only_the_readme_commands() -> None:
    makefile = (REPO / "Makefile").read_text()
    assert "test: test-packages lint typecheck unit" in makefile
    assert "TEST_PACKAGES := haproxy nginx" in makefile
    assert "test-browser: browser-packages install" in makefile
    ci = [
        line
        for line in (REPO / ".ci" / "run").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert ci == [
        "set -euo pipefail",
        'cd "$(dirname "${BASH_SOURCE[0]}")/.."',
        "make test",
        "make test-browser",
        "make test-docker",
    ]
