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
from typing import NoReturn

from model_store.cli import register as register_store
from scene_graph import FeaturizationError
from service.cli import register as register_service


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr (exit 2), not the usage block.

    Subcommands' parsers are made by ``add_subparsers``, which takes the parent's
    class, so every ``gnet`` command answers a bad flag alike.
    """

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def user_errors() -> tuple[type[BaseException], ...]:
    """What a command's input can cause (a bad path, a missing or malformed dataset): each is
    answered with its message on one line and exit 2, never a traceback."""
    errors: list[type[BaseException]] = [OSError, FeaturizationError]
    if importlib.util.find_spec("training") is not None:
        from training.data.errors import DatasetError

        errors.append(DatasetError)
    return tuple(errors)


def build_parser() -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = Parser(
        prog="gnet",
        description="GNet: manipulation action recognition and prediction from scene graphs.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    if importlib.util.find_spec("training") is not None:
        from training.commands import register as register_training

        register_training(commands)
        from gnet_cli.evaluate import register as register_evaluate

        register_evaluate(commands)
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
    except user_errors() as error:
        message = " ".join(str(error).split())  # one line, whatever the message held
        print(f"gnet {args.command}: error: {message}", file=sys.stderr)
        return 2
    return code
