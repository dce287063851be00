"""The command line: ``pendulum-id COMMAND ...``, one module per group of commands.

Errors in the input end the run with one line on stderr and exit status 2, no traceback, and
no output file left behind. Nothing outside this package imports it.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Sequence

import numpy as np

from pendulum_id.cli import analyze, batch, live, report
from pendulum_id.cli.options import EXIT_BAD_INPUT
from pendulum_id.core import __version__
from pendulum_id.core.errors import PendulumIdError, one_line

#: Exit status when stdout's reader has gone (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

__all__ = ["build_parser", "main"]

#: the groups of commands, each adding its subparsers (in the order of ``--help``)
COMMANDS = {"analyze, simulate, compare, demo": analyze.add_parsers,
            "report, replay": report.add_parsers,
            "live, emulate": live.add_parsers,
            "batch": batch.add_parsers}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``pendulum-id`` with every command's subparser."""
    parser = argparse.ArgumentParser(
        prog="pendulum-id",
        description="Identify the oscillation of a pendulum from a dual-axis accelerometer: "
                    "amplitudes, period, damping, predicted course.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in COMMANDS.values():
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pendulum-id`` command; returns the exit status."""
    parser = build_parser()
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
