"""The ``pickpoint`` console command.

Each room of the package contributes its sub-commands through a ``commands`` module that exposes
``register(subparsers)``; this file only lists those modules. Registration must stay cheap (no
torch/ultralytics import at module level) so that ``pickpoint --help`` answers instantly; heavy
imports belong inside the command handlers.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from pickpoint import __version__
from pickpoint.errors import PickpointError

#: Modules that add sub-commands. Each defines ``register(subparsers) -> None`` and sets
#: ``func`` (a callable taking the parsed namespace and returning an exit code) on its parsers.
COMMAND_MODULES: tuple[str, ...] = (
    "pickpoint.demo",
    "pickpoint.pipeline.commands",
    "pickpoint.eval.commands",
    "pickpoint.models.commands",
    "pickpoint.data.commands",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="pickpoint",
        description="RGB-D perception for fruit-harvesting robots (bunches, picking points, 3D).",
    )
    parser.add_argument("--version", action="version", version=f"pickpoint {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except PickpointError as exc:
        print(f"pickpoint {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
