#!/usr/bin/env python3
"""Benchmark ``pendulum-id analyze`` on a 130 s demo-like recording and a 1-hour recording.

Run by hand with the project's venv (not part of the test suite)::

    .venv/bin/python benchmarks/bench_analyze.py                 # 130 s and 1 h (~1-2 min)
    .venv/bin/python benchmarks/bench_analyze.py --long          # + a swinging hour, 10 hours
    .venv/bin/python benchmarks/bench_analyze.py --profile       # + cProfile of analyze()
    .venv/bin/python benchmarks/bench_analyze.py --quick         # 130 s recording only
    .venv/bin/python benchmarks/bench_analyze.py --hour-only     # 1-hour recording only

What it does:

1. Makes the recordings with the real CLI (``pendulum-id simulate``, from the bin directory
   of the python running this script) and caches them in OUT (default ``benchmarks/out/``,
   git-ignored). A recording is regenerated only if it is missing or was made with other
   options; its generation time and peak memory are kept in a sidecar ``.gen.json``.
2. Runs ``pendulum-id analyze FILE --radius 0.42 --method METHOD (improved by default, or paper) --json ... --angle-out ...``
   as a subprocess: wall time (``time.perf_counter`` around the run) and the peak resident
   set size of that very child (``ru_maxrss`` from ``os.wait4`` on its pid, which is what
   ``/usr/bin/time -v`` reports too, without a process in between). 3 runs of the 130 s
   recording (median), 1 of the hour.
3. In-process breakdown: ``import pendulum_id``, then ``read_recording`` vs ``analyze()`` vs
   writing the outputs, timed separately; with ``--profile`` a cProfile top 15 by cumulative
   time of ``analyze()`` (saved as ``OUT/analyze_<name>.prof``).
4. Prints a Markdown table of the results and writes it to ``OUT/results.md``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import platform
import pstats
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from common import cpu_model   # benchmarks/common.py (run from this folder's scripts)

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "out"
BIN = Path(sys.executable).parent          # the venv's bin dir (do not resolve the symlink)
CLI = BIN / ("pendulum-id.exe" if os.name == "nt" else "pendulum-id")

#: The paper's laboratory pendulum, as in the demo but with seed 1.
PENDULUM = ["--phi0-deg", "-40", "--length-eq", "0.388", "--radius", "0.42",
            "--viscous", "0.019", "--noise", "0.03", "--seed", "1"]
RADIUS = 0.42
METHOD = "improved"          # set by --method


def analyze_args() -> list[str]:
    return ["--radius", str(RADIUS), "--method", METHOD]


@dataclass
class Spec:
    name: str           # short label, also the file stem
    label: str          # for the table
    rate: str
    duration: str
    repeats: int
    pendulum: tuple[str, ...] = tuple(PENDULUM)

    @property
    def sim_args(self) -> list[str]:
        return list(self.pendulum) + ["--rate", self.rate, "--duration", self.duration]


DEMO = Spec("demo_130s", "130 s @ 501.476 Hz (demo-like)", "501.476", "130", 3)
HOUR = Spec("hour_3600s", "1 h @ 500 Hz (rests after 3 min)", "500", "3600", 1)
#: the hours that keep swinging (a crane's log, a long lab run): light damping
SWINGING = ("--phi0-deg", "-30", "--length-eq", "0.388", "--radius", "0.42", "--noise", "0.03",
            "--seed", "11")
SWING_HOUR = Spec("swing_3600s", "1 h @ 500 Hz, swinging (viscous 0.0008)", "500", "3600", 1,
                  SWINGING + ("--viscous", "0.0008"))
TEN_HOURS = Spec("swing_36000s", "10 h @ 500 Hz, swinging (viscous 0.00008)", "500", "36000",
                 1, SWINGING + ("--viscous", "0.00008"))


@dataclass
class Run:
    wall_s: float
    maxrss_mb: float
    returncode: int


@dataclass
class FileResult:
    spec: Spec
    path: Path
    samples: int
    size_mb: float
    gen: dict
    runs: list[Run] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    angle_rows: int = 0


# --------------------------------------------------------------------------- child processes

def _maxrss_mb(ru_maxrss: int) -> float:
    """ru_maxrss is KiB on Linux, bytes on macOS."""
    return ru_maxrss / (1024.0 * 1024.0) if sys.platform == "darwin" else ru_maxrss / 1024.0


def run_child(cmd: list[str], log: Path) -> Run:
    """Run ``cmd``; wall time around the whole run and the peak RSS of exactly this child.

    ``os.wait4`` returns the child's own rusage (unlike RUSAGE_CHILDREN, which is the maximum
    over every child ever waited for, so a big earlier run would mask later ones).
    """
    # the child writes its bytecode as an installed command does after its first run (a
    # shell with PYTHONDONTWRITEBYTECODE set made every run compile again each module
    # changed since its .pyc: 0.07 s of the 130 s command)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with open(log, "wb") as fh:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
        _, status, ru = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)   # keep Popen from waiting again
    return Run(wall, _maxrss_mb(ru.ru_maxrss), proc.returncode)


def check(run: Run, cmd: list[str], log: Path) -> None:
    if run.returncode != 0:
        tail = log.read_text(errors="replace")[-2000:]
        sys.exit(f"bench: command failed with status {run.returncode}: {' '.join(cmd)}\n{tail}")


def count_lines(path: Path) -> int:
    n = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 22):
            n += chunk.count(b"\n")
    return n


# --------------------------------------------------------------------------- the steps

def make_recording(spec: Spec, out: Path, force: bool) -> tuple[Path, dict]:
    """The recording of ``spec`` in ``out``, generated with the CLI unless cached."""
    path = out / f"{spec.name}.csv"
    side = out / f"{spec.name}.gen.json"
    cmd_args = ["simulate", str(path), "-q"] + spec.sim_args
    if not force and path.exists() and side.exists():
        try:
            gen = json.loads(side.read_text())
        except ValueError:
            gen = {}
        if gen.get("args") == spec.sim_args and gen.get("size") == path.stat().st_size:
            gen["cached"] = True
            print(f"  {path.name}: cached (generated in {gen['wall_s']:.1f} s)")
            return path, gen
    print(f"  {path.name}: generating with pendulum-id simulate ...", flush=True)
    cmd = [str(CLI)] + cmd_args
    log = out / f"{spec.name}.simulate.log"
    run = run_child(cmd, log)
    check(run, cmd, log)
    gen = {"args": spec.sim_args, "wall_s": run.wall_s, "maxrss_mb": run.maxrss_mb,
           "size": path.stat().st_size, "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    side.write_text(json.dumps(gen, indent=1))
    print(f"  {path.name}: generated in {run.wall_s:.1f} s, peak RSS {run.maxrss_mb:.0f} MB")
    gen["cached"] = False
    return path, gen


def bench_cli(res: FileResult, out: Path, repeats: int) -> None:
    js = out / f"{res.spec.name}.result.json"
    angle = out / f"{res.spec.name}.angle.csv"
    cmd = [str(CLI), "analyze", str(res.path)] + analyze_args() + ["--json", str(js),
                                                                   "--angle-out", str(angle)]
    log = out / f"{res.spec.name}.analyze.log"
    for k in range(repeats):
        run = run_child(cmd, log)
        check(run, cmd, log)
        res.runs.append(run)
        print(f"  analyze {res.path.name} run {k + 1}/{repeats}: {run.wall_s:.2f} s, "
              f"peak RSS {run.maxrss_mb:.0f} MB", flush=True)
    d = json.loads(js.read_text())
    res.summary = {"amplitudes": len(d.get("amplitudes") or []),
                   "period_s": (d.get("period_s") or {}).get("average"),
                   "delta_per_s": (d.get("delta_per_s") or {}).get("average"),
                   "stop_t": d.get("stop_t")}
    res.angle_rows = count_lines(angle) - 1


def breakdown(path: Path, out: Path, profile: bool) -> tuple[dict, str | None]:
    """In-process: import, read_recording, analyze(), writing the outputs, timed apart."""
    t0 = time.perf_counter()
    import pendulum_id  # noqa: F401
    from pendulum_id import AnalysisConfig, analyze
    from pendulum_id.io.readers import read_recording
    from pendulum_id.io.sinks import format_tables, write_angle_csv, write_json
    times = {"import": time.perf_counter() - t0}

    t0 = time.perf_counter()
    rec = read_recording(str(path))
    times["read_recording"] = time.perf_counter() - t0

    # The same configuration as `pendulum-id analyze --radius 0.42 --method METHOD`.
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=RADIUS, method=METHOD)
    t0 = time.perf_counter()
    result = analyze(rec, config=config)
    times["analyze()"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    write_json(result.to_dict(), out / f"{path.stem}.inproc.json")
    times["to_dict + write_json"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    write_angle_csv(result.course, out / f"{path.stem}.inproc.angle.csv")
    times["write_angle_csv"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    format_tables(result)
    times["format_tables"] = time.perf_counter() - t0
    times["n_samples"] = len(rec)
    times["n_course"] = len(result.course)

    text = None
    if profile:
        print("  profiling analyze() ...", flush=True)
        prof = cProfile.Profile()
        prof.enable()
        analyze(rec, config=config)
        prof.disable()
        prof.dump_stats(out / f"analyze_{path.stem}.prof")
        buf = io.StringIO()
        st = pstats.Stats(prof, stream=buf).strip_dirs().sort_stats("cumulative")
        st.print_stats(15)
        text = buf.getvalue()
        # Also by own (tottime) time: the cumulative view hides where the time is spent.
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).strip_dirs().sort_stats("tottime").print_stats(15)
        times["profile_tottime"] = buf.getvalue()
    return times, text


# --------------------------------------------------------------------------- report

def environment() -> str:
    import numpy
    import scipy
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE,
                                capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=HERE,
                               capture_output=True, text=True).stdout.strip()
        commit += " (src modified)" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "?"
    try:
        from importlib.metadata import version
        pid = version("pendulum-id")
    except Exception:   # noqa: BLE001
        pid = "?"
    cpu = cpu_model()
    return (f"{time.strftime('%Y-%m-%d %H:%M')}, pendulum-id {pid} @ {commit}, "
            f"Python {platform.python_version()}, numpy {numpy.__version__}, "
            f"scipy {scipy.__version__}, {platform.system()} {platform.machine()}, "
            f"{os.cpu_count()} CPUs ({cpu})")


def fmt_runs(runs: list[Run]) -> str:
    walls = [r.wall_s for r in runs]
    med = statistics.median(walls)
    if len(walls) == 1:
        return f"{med:.2f}"
    return f"{med:.2f} ({min(walls):.2f}–{max(walls):.2f})"


def report(results: list[FileResult], bd: tuple[str, dict] | None,
           prof: str | None) -> str:
    L = ["# pendulum-id analyze benchmark", "", environment(), ""]
    L += [f"`pendulum-id analyze FILE --radius 0.42 --method {METHOD} --json J --angle-out A`, "
          "one subprocess per run; wall = `time.perf_counter()` around the run, peak RSS = "
          "the child's `ru_maxrss` (`os.wait4`). Median of the runs, (min–max).", ""]
    L += ["| recording | samples | file MB | runs | analyze wall s | peak RSS MB | "
          "µs/sample | angle rows | amplitudes | simulate wall s | simulate RSS MB |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in results:
        med = statistics.median(x.wall_s for x in r.runs)
        rss = max(x.maxrss_mb for x in r.runs)
        g = r.gen
        gen_w = f"{g['wall_s']:.1f}" + (" (cached)" if g.get("cached") else "")
        gen_m = f"{g['maxrss_mb']:.0f}" if "maxrss_mb" in g else "?"
        L.append(f"| {r.spec.label} | {r.samples:,} | {r.size_mb:.1f} | {len(r.runs)} | "
                 f"{fmt_runs(r.runs)} | {rss:.0f} | {med / r.samples * 1e6:.1f} | "
                 f"{r.angle_rows:,} | {r.summary.get('amplitudes')} | {gen_w} | {gen_m} |")
    L.append("")
    for r in results:
        s = r.summary
        per = f"{s['period_s']:.5f} s" if s.get("period_s") else "n/a"
        dl = f"{s['delta_per_s']:.5f} 1/s" if s.get("delta_per_s") else "n/a"
        L.append(f"- {r.spec.name}: T = {per}, delta = {dl}, stop_t = {s.get('stop_t')}")
    L.append("")
    if bd is not None:
        name, t = bd
        L += [f"## In-process breakdown ({name}, {t['n_samples']:,} samples, "
              f"{t['n_course']:,} course rows)", "",
              "| step | s | share of steps |", "|---|---:|---:|"]
        steps = [k for k in t if not k.startswith(("n_", "profile"))]
        total = sum(t[k] for k in steps)
        for k in steps:
            L.append(f"| {k} | {t[k]:.3f} | {100 * t[k] / total:.0f} % |")
        L.append(f"| **total** | {total:.3f} | |")
        L.append("")
        us = t["analyze()"] / t["n_samples"] * 1e6
        L.append(f"analyze(): {us:.2f} µs per input sample, "
                 f"{t['analyze()'] / t['n_course'] * 1e6:.1f} µs per decimated sample.")
        L.append("")
    if prof is not None:
        L += [f"## cProfile of analyze() ({bd[0] if bd else ''}), top 15 by cumulative time",
              "", "```", prof.strip("\n"), "```", ""]
        if bd and "profile_tottime" in bd[1]:
            L += ["Top 15 by own time (tottime):", "", "```",
                  bd[1]["profile_tottime"].strip("\n"), "```", ""]
    return "\n".join(L)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="Benchmark `pendulum-id analyze` (wall time, peak RSS) on a 130 s "
                    "demo-like recording and a 1-hour 500 Hz recording, made with "
                    "`pendulum-id simulate` and cached in OUT.")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--hour-only", action="store_true",
                   help="only the 1-hour recording (generation, one CLI run, breakdown)")
    g.add_argument("--quick", action="store_true",
                   help="only the 130 s recording, one run; the in-process breakdown and "
                        "--profile then use it instead of the hour file")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, metavar="DIR",
                   help="where recordings, outputs and results.md go "
                        "(default: benchmarks/out/, git-ignored)")
    p.add_argument("--long", action="store_true",
                   help="also the hour that keeps swinging and 10 hours of it (simulate "
                        "takes 1.5 min and 1.8 GB for the 10 hours, analyze about 10 min; no "
                        "in-process breakdown of them)")
    p.add_argument("--profile", action="store_true",
                   help="print a cProfile top 15 (cumulative) of analyze() on the hour file")
    p.add_argument("--regenerate", action="store_true",
                   help="regenerate the recordings even if cached")
    p.add_argument("--repeats", type=int, default=None, metavar="N",
                   help="runs of the 130 s recording (default: 3, 1 with --quick)")
    p.add_argument("--method", choices=("improved", "paper"), default="improved",
                   help="the analysis method to time (default: %(default)s)")
    args = p.parse_args(argv)
    global METHOD
    METHOD = args.method

    if not CLI.exists():
        sys.exit(f"bench: {CLI} not found: run with the venv's python, e.g. "
                 ".venv/bin/python benchmarks/bench_analyze.py")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    specs = [HOUR] if args.hour_only else [DEMO] if args.quick else [DEMO, HOUR]
    specs += [SWING_HOUR, TEN_HOURS] if args.long else []
    results: list[FileResult] = []
    print(f"recordings in {out}:")
    for spec in specs:
        path, gen = make_recording(spec, out, args.regenerate)
        results.append(FileResult(spec, path, count_lines(path) - 1,
                                  path.stat().st_size / 1e6, gen))

    print("pendulum-id analyze (subprocess):")
    for r in results:
        n = r.spec.repeats
        if r.spec is DEMO:
            n = args.repeats if args.repeats is not None else (1 if args.quick else n)
        bench_cli(r, out, max(1, n))

    # the hour file, or the 130 s one with --quick (not the long ones: read whole in process)
    target = [r for r in results if r.spec not in (SWING_HOUR, TEN_HOURS)][-1]
    print(f"in-process breakdown on {target.path.name}:", flush=True)
    times, prof = breakdown(target.path, out, args.profile)
    text = report(results, (target.spec.name, times), prof)
    (out / "results.md").write_text(text + "\n", encoding="utf-8")
    print()
    print(text)
    print(f"written to {out / 'results.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
