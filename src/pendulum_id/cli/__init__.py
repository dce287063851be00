"""The command line: ``pendulum-id COMMAND ...``, one module per group of commands.

Errors in the input end the run with one line on stderr and exit status 2, no traceback, and
no output file left behind. Nothing outside this package imports it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from collections.abc import Sequence

import numpy as np

from pendulum_id.cli.options import EXIT_BAD_INPUT
from pendulum_id.core import __version__
from pendulum_id.core.errors import PendulumIdError, one_line

#: Exit status when stdout's reader has gone (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

__all__ = ["build_parser", "main"]

#: the groups of commands and the module adding their subparsers (``add_parsers``), in the
#: order of ``--help``
COMMANDS = {("analyze", "simulate", "compare", "demo"): "pendulum_id.cli.analyze",
            ("report", "replay"): "pendulum_id.cli.report",
            ("live", "emulate"): "pendulum_id.cli.live",
            ("batch",): "pendulum_id.cli.batch"}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser of ``pendulum-id`` with every command's subparser, or with those
    of ``command``'s group only (a command imports its own modules, not the live link's or
    the web view's: 0.07 s of every ``analyze``)."""
    parser = argparse.ArgumentParser(
        prog="pendulum-id",
        description="Identify the oscillation of a pendulum from a dual-axis accelerometer: "
                    "amplitudes, period, damping, predicted course.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups = [m for names, m in COMMANDS.items() if command in names] or list(COMMANDS.values())
    for module in groups:
        importlib.import_module(module).add_parsers(sub)
    return parser


def _command(argv: Sequence[str]) -> str | None:
    """The command ``argv`` names, if its first word that is no option is one."""
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if any(first in names for names in COMMANDS) else None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pendulum-id`` command; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command(argv))
    args = parser.parse_args(argv)
    try:
        # numerical warnings are no output of a command: a real problem is an error line
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return args.func(args)
    except PendulumIdError as exc:
        print(f"pendulum-id: error: {one_line(str(exc))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pendulum-id: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (``| head``): stop quietly, as a shell tool does;
        # stdout goes to devnull so the interpreter's last flush cannot fail again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
