#!/usr/bin/env python3
"""Benchmark ``pendulum-id batch``: recordings per minute on one process, on local processes
and on a Dask LocalCluster, and the speed-up against one process (issue 15's acceptance).

Run by hand with the project's venv (not part of the test suite)::

    .venv/bin/python benchmarks/bench_batch.py                  # 200 recordings of 130 s
    .venv/bin/python benchmarks/bench_batch.py --n 20           # a quicker run
    .venv/bin/python benchmarks/bench_batch.py --method paper   # the paper's method

What it does:

1. Simulates N recordings (default 200 of 130 s at 500 Hz) of the paper's laboratory
   pendulum with varied seeds, releases (angle, side and hold time) and damping, and writes
   them as CSV into OUT/recordings (default ``benchmarks/out/batch/``, git-ignored). They are
   kept and reused while the sidecar ``recordings.json`` says they were made with the same
   options (``--regenerate`` makes them anew).
2. Runs ``pendulum-id batch OUT/recordings --out RESULTS --radius 0.42 --method METHOD`` as a
   subprocess, each time into an empty RESULTS (nothing skipped): ``--workers 1`` (one
   process: the tasks run in the command's own process), ``--workers W`` (local processes),
   ``--dask local --workers W`` (a LocalCluster of W worker processes, one thread each), then
   once more ``--workers W`` into the full RESULTS (every recording unchanged: the cost of
   resuming). Wall time is ``time.perf_counter`` around the subprocess: interpreter start,
   imports, the cluster's start, the analyses, the table. CPU seconds are those of the
   command and the processes it waited for (``RUSAGE_CHILDREN``); CPU s / wall s is how many
   cores the run kept busy (on an idle machine about 1 for one process and up to W for W
   workers), and the load average at the end of each run tells how much else the machine
   ran meanwhile: on a shared machine the speed-up follows the cores the run was given.
3. Before and after the runs, times a pure-Python loop on one process and on W at once: the
   speed-up the machine allowed a perfectly parallel job then (on a shared machine far below
   W), the yardstick for the batch's speed-up.
4. Prints a Markdown table (recordings per minute, speed-up against one process) and writes
   it, with the machine, to OUT/results.md.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from common import cpu_model  # benchmarks/common.py (run from this folder's scripts)

from pendulum_id.io.sinks import atomic_write
from pendulum_id.sim.simulate import SimulationConfig, csv_writer, simulate

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent          # the venv's bin dir (do not resolve the symlink)
CLI = BIN / ("pendulum-id.exe" if os.name == "nt" else "pendulum-id")
RADIUS = 0.42


def configs(n: int, duration: float, rate: float) -> list[SimulationConfig]:
    """N variations of the paper's pendulum: release angle and side, hold, damping, seed."""
    rng = np.random.default_rng(15)
    out = []
    for k in range(n):
        phi0 = float(rng.uniform(15.0, 45.0)) * (1 if k % 2 else -1)
        out.append(SimulationConfig(phi0_deg=round(phi0, 2), length_eq=0.388, radius=RADIUS,
                                    viscous=round(float(rng.uniform(0.01, 0.03)), 4),
                                    hold=round(float(rng.uniform(0.5, 3.0)), 2),
                                    duration=duration, rate=rate, noise=0.03, seed=100 + k))
    return out


def make_recordings(folder: Path, n: int, duration: float, rate: float,
                    regenerate: bool) -> float:
    """Write the recordings (unless they are there, made alike); the seconds it took."""
    spec = {"n": n, "duration": duration, "rate": rate, "version": 1}
    side = folder / "recordings.json"
    if not regenerate and side.exists() and json.loads(side.read_text()) == spec:
        return 0.0
    folder.mkdir(parents=True, exist_ok=True)
    for p in folder.glob("*.csv"):
        p.unlink()
    t0 = time.perf_counter()
    for k, cfg in enumerate(configs(n, duration, rate)):
        rec, _ = simulate(cfg)
        atomic_write(folder / f"rec_{k:04d}.csv", csv_writer(rec))
    side.write_text(json.dumps(spec))
    return time.perf_counter() - t0


def run_batch(recordings: Path, results: Path, method: str, extra: list[str],
              fresh: bool = True) -> tuple[float, float, float, str]:
    """One ``pendulum-id batch`` run: wall time, CPU seconds of it and its processes, the
    machine's 1-minute load average at its end, its summary line."""
    if fresh and results.exists():
        for p in sorted(results.rglob("*"), reverse=True):
            p.unlink() if p.is_file() else p.rmdir()
    cmd = [str(CLI), "batch", str(recordings), "--out", str(results), "--radius", str(RADIUS),
           "--method", method, *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr.strip()}")
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return wall, cpu, os.getloadavg()[0], proc.stdout.strip().splitlines()[-1]


def _spin(n: int) -> float:
    """A pure-Python loop: its wall time."""
    t0, x = time.perf_counter(), 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_speedup(workers: int, n: int = 10_000_000) -> float:
    """The speed-up ``workers`` copies of a CPU-bound loop get over one, right now: what the
    machine (and whatever else runs on it) allows a perfectly parallel job."""
    one = _spin(n)
    with concurrent.futures.ProcessPoolExecutor(workers) as pool:
        list(pool.map(_spin, [1000] * workers))         # the workers started
        t0 = time.perf_counter()
        list(pool.map(_spin, [n] * workers))
        many = time.perf_counter() - t0
    return workers * one / many


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200, help="recordings (default 200)")
    ap.add_argument("--duration", type=float, default=130.0, help="seconds each (default 130)")
    ap.add_argument("--rate", type=float, default=500.0, help="sample rate (default 500 Hz)")
    ap.add_argument("--workers", type=int, default=2, help="processes / Dask workers (2)")
    ap.add_argument("--method", default="improved", choices=("improved", "paper"))
    ap.add_argument("--out", type=Path, default=HERE / "out" / "batch")
    ap.add_argument("--regenerate", action="store_true", help="simulate the recordings anew")
    args = ap.parse_args()

    recordings = args.out / "recordings"
    made = make_recordings(recordings, args.n, args.duration, args.rate, args.regenerate)
    print(f"{args.n} recordings of {args.duration:g} s at {args.rate:g} Hz in {recordings}"
          + (f" (simulated in {made:.0f} s)" if made else " (reused)"), flush=True)
    w = str(args.workers)
    #: (label, options, results folder, into an empty folder)
    runs = [("one process (--workers 1)", ["--workers", "1"], "results_one", True),
            (f"local processes (--workers {w})", ["--workers", w], "results_processes", True),
            (f"Dask LocalCluster, {w} workers (--dask local)",
             ["--dask", "local", "--workers", w], "results_dask", True),
            (f"re-run, all unchanged (--workers {w})", ["--workers", w], "results_processes",
             False)]
    rows = []
    ideal = [machine_speedup(args.workers)]
    for label, extra, folder, fresh in runs:
        wall, cpu, load, summary = run_batch(recordings, args.out / folder, args.method,
                                             extra, fresh)
        rows.append((label, wall, cpu, load))
        print(f"  {label}: {wall:.1f} s, {cpu:.1f} CPU s, load {load:.1f}  [{summary}]",
              flush=True)
    ideal.append(machine_speedup(args.workers))
    base = rows[0][1]
    lines = [f"`pendulum-id batch`, {args.n} recordings of {args.duration:g} s at "
             f"{args.rate:g} Hz, `--method {args.method}`",
             "", "| run | wall s | recordings/min | speed-up vs one process | CPU s | "
             "cores busy (CPU s / wall s) | load average (1 min, at the end) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for label, wall, cpu, load in rows:
        lines.append(f"| {label} | {wall:.1f} | {60.0 * args.n / wall:.1f} | "
                     f"{base / wall:.2f} | {cpu:.0f} | {cpu / wall:.2f} | {load:.1f} |")
    lines += ["", f"A CPU-bound loop on {args.workers} processes got a speed-up of "
              f"{ideal[0]:.2f} before the runs and {ideal[1]:.2f} after them (what the "
              "machine allowed a perfectly parallel job)."]
    lines += ["", f"machine: {cpu_model()}, {os.cpu_count()} logical CPUs, Python "
              f"{platform.python_version()}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"]
    text = "\n".join(lines)
    print("\n" + text)
    (args.out / "results.md").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
