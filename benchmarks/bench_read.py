#!/usr/bin/env python3
"""Benchmark reading the 1-hour CSV: pendulum-id's reader against pyarrow, polars and pandas.

Run by hand with the project's venv (not part of the test suite)::

    .venv/bin/python benchmarks/bench_read.py                  # the hour, 7 repeats
    .venv/bin/python benchmarks/bench_read.py --file REC.csv --repeats 9

The recording is made once with the real CLI (``pendulum-id simulate OUT/hour_swing.csv
--duration 3600 --rate 500 --viscous 0.0008 --phi0-deg -30 --noise 0.03 --seed 11``, the
hour that keeps swinging) and kept in OUT (default ``benchmarks/out/``, git-ignored).

Every reader runs in this process, from the file to float64 numpy arrays of the three
columns; the readers take turns within each repeat, so a busy machine slows them alike.
Printed: the median (min-max) of the repeats per reader, and each one's median over the
fastest bare reader's (the ratio is what to compare between machines). Rows:

- ``pendulum-id`` - ``read_recording(FILE)``, the columnar reader (pyarrow) when installed;
- ``pendulum-id careful`` - the same with ``readers.USE_COLUMNAR = False`` (no pyarrow);
- ``pyarrow`` - ``pyarrow.csv.read_csv(FILE)`` and ``to_numpy()`` of each column;
- ``polars`` - ``polars.read_csv(FILE)`` and ``to_numpy()``;
- ``pandas`` - ``pandas.read_csv(FILE)`` (C engine) and ``to_numpy()``.

A reader that is not installed is left out. The arrays of ``pendulum-id`` and ``careful`` are
checked to be identical bit for bit.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from common import cpu_model   # benchmarks/common.py (run from this folder's scripts)

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
CLI = BIN / ("pendulum-id.exe" if os.name == "nt" else "pendulum-id")
HOUR_ARGS = ["--duration", "3600", "--rate", "500", "--viscous", "0.0008", "--phi0-deg", "-30",
             "--noise", "0.03", "--seed", "11"]


def ours(path: str):
    from pendulum_id.io import readers
    readers.USE_COLUMNAR = True
    rec = readers.read_recording(path)
    return rec.t, rec.a_t, rec.a_n


def careful(path: str):
    from pendulum_id.io import readers
    readers.USE_COLUMNAR = False
    try:
        rec = readers.read_recording(path)
    finally:
        readers.USE_COLUMNAR = True
    return rec.t, rec.a_t, rec.a_n


def bare_pyarrow(path: str):
    import pyarrow.csv
    table = pyarrow.csv.read_csv(path)
    return [table.column(i).to_numpy() for i in range(table.num_columns)]


def bare_polars(path: str):
    import polars
    frame = polars.read_csv(path)
    return [frame[c].to_numpy() for c in frame.columns]


def bare_pandas(path: str):
    import pandas
    frame = pandas.read_csv(path)
    return [frame[c].to_numpy() for c in frame.columns]


READERS = {"pendulum-id": (ours, None), "pendulum-id careful": (careful, None),
           "pyarrow": (bare_pyarrow, "pyarrow"), "polars": (bare_polars, "polars"),
           "pandas": (bare_pandas, "pandas")}
BARE = ("pyarrow", "polars", "pandas")


def installed(module: str | None) -> bool:
    if module is None:
        return True
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--file", type=Path, help="a recording (default: the hour, made once)")
    ap.add_argument("--out", type=Path, default=HERE / "out")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-careful", action="store_true", help="leave the pure reader out")
    args = ap.parse_args()
    path = args.file
    if path is None:
        args.out.mkdir(parents=True, exist_ok=True)
        path = args.out / "hour_swing.csv"
        if not path.exists():
            print(f"making {path} with pendulum-id simulate ...", flush=True)
            subprocess.run([str(CLI), "simulate", str(path), "-q", *HOUR_ARGS], check=True)
    path = str(path)
    readers = {k: f for k, (f, mod) in READERS.items() if installed(mod)
               and not (args.skip_careful and k == "pendulum-id careful")}
    for f in readers.values():      # imports and the first read out of the timing
        f(path)
    times: dict[str, list[float]] = {k: [] for k in readers}
    for r in range(args.repeats):
        for k, f in readers.items():
            t0 = time.perf_counter()
            f(path)
            times[k].append(time.perf_counter() - t0)
        print(f"  repeat {r + 1}/{args.repeats}", flush=True)
    if "pendulum-id careful" in readers:
        a, b = ours(path), careful(path)
        same = all(x.tobytes() == y.tobytes() for x, y in zip(a, b))
        print(f"pendulum-id and careful arrays identical: {same}")
    size = Path(path).stat().st_size / 1e6
    print(f"\n{path}: {size:.1f} MB; {args.repeats} repeats; {os.cpu_count()} CPUs "
          f"({cpu_model()}); Python {sys.version.split()[0]}")
    med = {k: statistics.median(v) for k, v in times.items()}
    fastest = min((med[k] for k in BARE if k in med), default=None)
    print("\n| reader | median s | min-max s | / fastest bare |\n|---|---:|---:|---:|")
    for k, v in times.items():
        ratio = f"{med[k] / fastest:.2f}" if fastest else "-"
        print(f"| {k} | {med[k]:.3f} | {min(v):.3f}-{max(v):.3f} | {ratio} |")


if __name__ == "__main__":
    main()
