"""The ``gnet`` command: one entry point, a subcommand per job.

Each side registers its own subcommands and imports its heavy stack only when
one of them runs, so ``gnet serve`` never loads torch and ``gnet train`` never
loads the web stack. The training commands are registered only where the
``training`` package is installed: the service image ships without it.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from collections.abc import Sequence

from model_store.cli import register as register_store
from service.cli import register as register_service


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gnet",
        description="GNet: manipulation action recognition and prediction from scene graphs.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    if importlib.util.find_spec("training") is not None:
        from training.commands import register as register_training

        register_training(commands)
    register_store(commands)
    register_service(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.handler(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return code
