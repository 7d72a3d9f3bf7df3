"""Render ``gnet.conf.template`` for N replicas (standard library only).

    python deploy/nginx/render.py --listen 8080 gnet-1:8000 gnet-2:8000 gnet-3:8000 > gnet.conf

``gnet.conf`` is this output for the compose file's three replicas (a test
keeps the two in step); the nginx tests render it for their 127.0.0.1 ports
and check it with ``nginx -t``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

TEMPLATE = Path(__file__).with_name("gnet.conf.template")


def render(listen: str, servers: Sequence[str]) -> str:
    """The configuration for replicas at ``servers`` (``host:port`` each)."""
    if not servers:
        raise ValueError("at least one replica")
    lines = "\n".join(f"    server {address} max_fails=2 fail_timeout=5s;" for address in servers)
    return TEMPLATE.read_text().replace("@LISTEN@", listen).replace("@SERVERS@", lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--listen", default="8080", help="what nginx listens on")
    parser.add_argument("servers", nargs="+", help="replica addresses, host:port")
    args = parser.parse_args(argv)
    sys.stdout.write(render(args.listen, args.servers))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
