"""Render ``haproxy.cfg.template`` for N replicas (standard library only).

    python deploy/haproxy/render.py --bind :8080 gnet-1:8000 gnet-2:8000 gnet-3:8000 > haproxy.cfg

The compose file's ``haproxy.cfg`` is this output for its three replicas
(a test keeps the two in step); the replica tests render it for their
127.0.0.1 ports.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

TEMPLATE = Path(__file__).with_name("haproxy.cfg.template")


def render(bind: str, servers: Sequence[str]) -> str:
    """The configuration for replicas at ``servers`` (``host:port`` each)."""
    if not servers:
        raise ValueError("at least one replica")
    lines = "\n".join(
        f"    server gnet-{i} {address} check" for i, address in enumerate(servers, start=1)
    )
    return TEMPLATE.read_text().replace("@BIND@", bind).replace("@SERVERS@", lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bind", default=":8080", help="address haproxy listens on")
    parser.add_argument("servers", nargs="+", help="replica addresses, host:port")
    args = parser.parse_args(argv)
    sys.stdout.write(render(args.bind, args.servers))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
