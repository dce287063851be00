"""``pendulum-id batch INPUTS... --out RESULTS``: many recordings in parallel into one table
(the work itself is :mod:`pendulum_id.batch`)."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
from pathlib import Path

from pendulum_id import batch
from pendulum_id.cli.options import (
    add_analysis_options,
    add_reading_options,
    analysis_config,
    given_options,
    reading_options,
)
from pendulum_id.cli.progress import ProgressBar

#: Exit status when the table is written but some recordings of this run gave an error or
#: failed (their rows say why); 2 stays for bad options, as for every command.
EXIT_SOME_FAILED = 1


def _cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:                  # not on every platform
        return os.cpu_count() or 1


def _workers(text: str) -> int:
    """``--workers``: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM ends the batch as Ctrl-C does (the table of what finished is written)."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt
    try:
        old = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:                      # not the main thread: leave it as it is
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def settings_from_args(args: argparse.Namespace) -> batch.Settings:
    """The batch's :class:`~pendulum_id.batch.Settings` from the reading and analysis
    options (checked here, once, before any work)."""
    read = reading_options(args)
    if read["calibration"]:
        read["calibration"] = str(Path(read["calibration"]).resolve())  # for every worker
    return batch.settings_from(read, analysis_config(args, sample_rate=1.0),
                               given_options(args))


def cmd_batch(args: argparse.Namespace) -> int:
    """``pendulum-id batch INPUTS... --out RESULTS``."""
    settings = settings_from_args(args)
    bar: ProgressBar | None = None

    def progress(n: int) -> None:
        nonlocal bar
        if bar is None:
            if n == 0:                      # nothing to do: everything unchanged
                return
            bar = ProgressBar(n, "batch", enabled=None if not args.quiet else False)
            bar.update(0)
        else:
            bar.advance(n)

    try:
        with _sigterm_interrupts():
            summary = batch.run_batch(args.inputs, args.out, settings, workers=args.workers,
                                      dask=args.dask, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    for item in summary.unmatched:
        print(f"pendulum-id: warning: no recording matches {item!r}", file=sys.stderr)
    if not args.quiet:
        print(f"batch: {summary.found} recordings: {summary.done} analysed ({summary.ok} ok, "
              f"{summary.error} error, {summary.failed} failed), {summary.skipped} unchanged "
              f"(skipped) in {summary.elapsed_s:.1f} s; table "
              f"{Path(args.out) / batch.TABLE}")
    return EXIT_SOME_FAILED if summary.error or summary.failed else 0


def add_parsers(sub) -> None:
    """``batch``."""
    p = sub.add_parser(
        "batch", help="analyse many recordings in parallel into one table",
        description="Analyse many recordings (files, globs, folders) in parallel: one row per "
                    "recording and per segment (free-swing segments; phyphox START/PAUSE "
                    "runs) in RESULTS/results.parquet with the "
                    "headline figures and their standard errors, each recording's JSON in "
                    "RESULTS/json/. A recording that fails is a row with its error. A re-run "
                    "skips what is done and unchanged (content hash and settings), so an "
                    "interrupted batch resumes. Needs the [batch] extra (pyarrow); --dask "
                    "the [dask] extra. Exit status: 0 when every recording analysed is ok, "
                    "1 when some gave an error or failed (the table is written all the "
                    "same), 2 for bad options, no recording found or a scheduler out of "
                    "reach, 130 when interrupted.")
    p.add_argument("inputs", nargs="+", metavar="INPUT",
                   help="a recording, a glob (quoted: 'data/**/*.csv') or a folder (searched "
                        "for .csv .txt .tsv .dat .zip; a phyphox export folder is one "
                        "recording)")
    p.add_argument("--out", required=True, metavar="RESULTS", help="the output folder")
    p.add_argument("--workers", type=_workers, default=_cores(), metavar="N",
                   help="local processes, or the workers of --dask local (default: the "
                        "cores, %(default)s here)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run the tasks on a Dask distributed scheduler (tcp://HOST:PORT; the "
                        "recordings' paths must be readable by its workers), or 'local' for a "
                        "LocalCluster of --workers processes")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_reading_options(p, recording=False)
    add_analysis_options(p)
    p.set_defaults(func=cmd_batch)
