"""The ``pickpoint`` console command.

Each room of the package contributes its sub-commands through a ``commands`` module that exposes
``register(subparsers)``; this file only lists those modules. Registration must stay cheap (no
torch/ultralytics import at module level) so that ``pickpoint --help`` answers instantly; heavy
imports belong inside the command handlers.

One error style for every command (docs/trust.md):

* a :class:`~pickpoint.errors.PickpointError` (bad input, configuration) prints one line
  ``pickpoint <cmd>: error: <message>`` and exits 2;
* Ctrl-C prints ``pickpoint <cmd>: interrupted`` (and what was left behind, when the command
  says so) and exits 130;
* any other exception is a bug: one line ``pickpoint <cmd>: internal error: <Type>: <message>
  (run with --debug for the traceback)`` and exit 3.

``--debug`` (before or after the command name) or the environment variable
``PICKPOINT_DEBUG=1`` prints the full traceback first and turns on pickpoint's debug log.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import traceback
from collections.abc import Sequence

from pickpoint import __version__
from pickpoint.errors import PickpointError

__all__ = ["COMMAND_MODULES", "DEBUG_ENV", "build_parser", "main"]

#: Modules that add sub-commands. Each defines ``register(subparsers) -> None`` and sets
#: ``func`` (a callable taking the parsed namespace and returning an exit code) on its parsers.
COMMAND_MODULES: tuple[str, ...] = (
    "pickpoint.demo",
    "pickpoint.pipeline.commands",
    "pickpoint.eval.commands",
    "pickpoint.eval.explain_commands",
    "pickpoint.eval.second_look_commands",
    "pickpoint.models.commands",
    "pickpoint.models.seg_commands",
    "pickpoint.data.commands",
    "pickpoint.robot.commands",
    "pickpoint.robot.harvest.report_commands",
    "pickpoint.robot.sim.commands",
    "pickpoint.serve.commands",
)

#: Environment variable that, set to anything but ``""``/``0``, acts like ``--debug``.
DEBUG_ENV = "PICKPOINT_DEBUG"

#: Exit codes: bad input, interrupted (128 + SIGINT, as shells report it), internal error.
EXIT_ERROR, EXIT_INTERRUPTED, EXIT_INTERNAL = 2, 130, 3

_DEBUG_HELP = f"show full tracebacks and debug messages (or set {DEBUG_ENV}=1)"
#: Longest message of an unexpected exception echoed on the one line (reprs can be huge).
_MAX_INTERNAL_MSG = 500


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every registered sub-command."""
    parser = argparse.ArgumentParser(
        prog="pickpoint",
        description="RGB-D perception for fruit-harvesting robots (bunches, picking points, 3D).",
    )
    parser.add_argument("--version", action="version", version=f"pickpoint {__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    for sub in subparsers.choices.values():  # also accept `pickpoint detect ... --debug`
        if "--debug" not in sub._option_string_actions:
            sub.add_argument(
                "--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP
            )
    return parser


def _debug_requested(args: argparse.Namespace | None) -> bool:
    if args is not None and getattr(args, "debug", False):
        return True
    return os.environ.get(DEBUG_ENV, "").strip() not in ("", "0")


def _one_line(text: object, limit: int | None = None) -> str:
    """``text`` on one line (multi-line parser messages joined), cut to ``limit`` chars."""
    line = " ".join(part.strip() for part in str(text).splitlines() if part.strip())
    if limit is not None and len(line) > limit:
        line = line[: limit - 3] + "..."
    return line


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever ``sys.stderr`` is at the time of the record (tests swap it)."""

    @property  # type: ignore[override]
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:  # StreamHandler.__init__ assigns it
        pass


def _enable_debug_log() -> tuple[logging.Logger, logging.Handler, int]:
    """Route pickpoint's debug log (e.g. the traceback of each frame ``detect`` skipped) to
    stderr; returns what :func:`_restore_log` needs to undo it."""
    log = logging.getLogger("pickpoint")
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("pickpoint: debug: %(name)s: %(message)s"))
    previous = log.level
    log.addHandler(handler)
    log.setLevel(logging.DEBUG)
    return log, handler, previous


def _restore_log(state: tuple[logging.Logger, logging.Handler, int] | None) -> None:
    if state is not None:
        log, handler, previous = state
        log.removeHandler(handler)
        log.setLevel(previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code.

    Never lets a traceback reach the user unless ``--debug`` / ``PICKPOINT_DEBUG`` asks for
    it; see the module docstring for the messages and exit codes.
    """
    args: argparse.Namespace | None = None
    prog = "pickpoint"
    log_state = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if args.command:
            prog = f"pickpoint {args.command}"
        if _debug_requested(args):
            log_state = _enable_debug_log()
        if not getattr(args, "func", None):
            parser.print_help()
            return 0
        return int(args.func(args) or 0)
    except PickpointError as exc:
        if _debug_requested(args):
            traceback.print_exc()
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt as exc:
        if _debug_requested(args):
            traceback.print_exc()
        detail = _one_line(exc)
        print(f"{prog}: interrupted" + (f": {detail}" if detail else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: say so in one line, traceback only on request
        if _debug_requested(args):
            traceback.print_exc()
        msg = _one_line(exc, _MAX_INTERNAL_MSG)
        what = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
        print(
            f"{prog}: internal error: {what} (run with --debug for the traceback)", file=sys.stderr
        )
        return EXIT_INTERNAL
    finally:
        _restore_log(log_state)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
