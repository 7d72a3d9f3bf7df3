"""``gnet serve``: the inference service under uvicorn.

The handler imports uvicorn and the app only when it runs, so the ``gnet``
parser (and ``gnet train``) never loads the web stack. The listening socket
is bound here, before uvicorn starts, and so is the v2 gRPC server's
(``GNET_GRPC_PORT``), so that ``--port 0`` / ``GNET_GRPC_PORT=0`` can log the
ports actually chosen in one structured ``listening`` line (``port``,
``grpc_port``) — the line a supervisor, or a test, waits for. Both servers
run in one event loop over one :class:`~service.assembly.Service`.
"""

from __future__ import annotations

import argparse
import asyncio
import gc
import logging
import socket
import sys
from typing import Any

log = logging.getLogger("gnet.service")


def _bind(host: str, port: int) -> socket.socket:
    family, kind, proto, _, address = socket.getaddrinfo(
        host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
    )[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(address)
    sock.set_inheritable(True)
    return sock


def _serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from service.connection_guard import ConnectionLimits, guarded_protocol
    from service.logs import configure_logging
    from service.settings import Settings

    given: dict[str, Any] = {
        "store": args.store,
        "host": args.host,
        "port": args.port,
        "models": args.models,
        "log_level": args.log_level,
    }
    try:
        settings = Settings(**{k: v for k, v in given.items() if v is not None})
    except ValidationError as error:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'settings'}: {e['msg']}"
            for e in error.errors()
        )
        print(f"gnet serve: error: invalid settings: {problems}", file=sys.stderr)
        return 2
    configure_logging(settings.log_level)
    try:
        sock = _bind(settings.host, settings.port)
    except OSError as error:
        print(
            f"gnet serve: cannot listen on {settings.host}:{settings.port}: {error}",
            file=sys.stderr,
        )
        return 1
    host, port = sock.getsockname()[:2]
    config = uvicorn.Config(
        "unused",
        host=host,
        port=port,
        log_config=None,
        access_log=False,
        log_level=settings.log_level,
        timeout_graceful_shutdown=10,
        ws_max_size=settings.max_body_bytes,
        ws_max_queue=settings.ws_max_queue,
        # httptools with deadlines and caps of our own (service/connection_guard.py): the
        # header deadline and byte cap, the body's minimum rate, and a connection cap that
        # still answers the health probes (uvicorn's limit_concurrency answers them 503).
        http=guarded_protocol(
            ConnectionLimits(
                header_timeout_s=settings.header_timeout_s,
                max_header_bytes=settings.max_header_bytes,
                body_timeout_s=settings.body_timeout_s,
                body_min_bytes_per_s=settings.body_min_bytes_per_s,
                max_connections=settings.max_connections,
            )
        ),
        timeout_keep_alive=settings.keep_alive_s,
    )
    try:
        with asyncio.Runner(loop_factory=config.get_loop_factory()) as runner:
            return runner.run(_run(settings, config, sock))
    except KeyboardInterrupt:
        return 0


async def _run(settings: Any, config: Any, sock: socket.socket) -> int:
    """HTTP (uvicorn) and gRPC in one event loop, over one engine."""
    import uvicorn

    from service.app import create_app
    from service.assembly import Service
    from service.grpc.server import grpc_server

    try:
        service = Service(settings)
    except ValueError as error:  # e.g. the API keys file is missing or malformed
        print(f"gnet serve: error: {error}", file=sys.stderr)
        return 2
    try:
        grpc, grpc_port = grpc_server(service, settings.host, settings.grpc_port)
    except OSError as error:
        print(
            f"gnet serve: cannot listen for gRPC on {settings.host}:{settings.grpc_port}: {error}",
            file=sys.stderr,
        )
        return 1
    host, port = sock.getsockname()[:2]
    log.info(
        "listening on %s:%s (gRPC %s), store %s",
        host,
        port,
        grpc_port,
        settings.store,
        extra={
            "fields": {"event": "listening", "host": host, "port": port, "grpc_port": grpc_port}
        },
    )
    config.app = create_app(service=service)
    await grpc.start()
    await service.start()
    # Everything imported and built so far lives as long as the process: out of the
    # collector's sight, a full collection no longer walks those ~70,000 objects
    # (~30-90 ms each here, the v2 and /predict p99 under load; benchmarks/README.md).
    gc.freeze()
    try:
        await uvicorn.Server(config).serve(sockets=[sock])
    finally:
        await grpc.stop(grace=5)
        await service.stop()
    return 0


def register(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    serve = commands.add_parser(
        "serve", help="serve the store's models over HTTP (settings: GNET_* variables)"
    )
    serve.add_argument(
        "--store", help="store folder or s3://bucket/prefix (default $GNET_STORE, else store/)"
    )
    serve.add_argument("--host", help="address to listen on (default $GNET_HOST, else 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (default $GNET_PORT, else 8000; 0: any)")
    serve.add_argument("--models", help="comma-separated models to serve (default: all)")
    serve.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    serve.set_defaults(handler=_serve)
