#!/usr/bin/env python3
"""Benchmark the live web view: updates a second received in the browser, and the server's
CPU share, while ``pendulum-id replay`` streams the demo recording.

Run by hand with the project's venv (not part of the test suite)::

    .venv/bin/python benchmarks/bench_web.py                    # speed 1, 30 s window
    .venv/bin/python benchmarks/bench_web.py --speeds 1,4,10 --window 20

For each speed it

1. starts the real command ``pendulum-id replay OUT/web_demo.csv --radius 0.42 --speed X
   --web 127.0.0.1:0 -q`` as a subprocess (the recording is the demo's, written once to OUT);
2. opens the page in headless Chromium (Debian's /usr/bin/chromium, else Playwright's), waits
   for the first update, then measures over ``--window`` seconds of wall time:
   - *updates/s*: data messages counted by the page (``pendulumView.messages``) over the
     window, and the lowest and highest count of any whole second in it;
   - *server CPU*: user + system time of the server process (all its threads) from
     ``/proc/PID/stat`` over the window, divided by the wall time: 100 % = one core;
   - *server RSS*: ``VmRSS`` from ``/proc/PID/status`` at the end;
3. stops the server with SIGINT (its pid, nothing else).

Results are printed as a Markdown table and written to ``OUT/web_results.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_OUT = HERE / "out"
BIN = Path(sys.executable).parent
CLI = BIN / "pendulum-id"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (all threads), from /proc/PID/stat."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / TICKS      # utime, stime (fields 14, 15)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def demo_recording(out: Path) -> Path:
    path = out / "web_demo.csv"
    if not path.exists():
        from pendulum_id.sim.simulate import paper_demo_config, simulate, write_csv
        rec, _ = simulate(paper_demo_config())
        write_csv(rec, path)
    return path


def measure(rec: Path, speed: float, window: float, browser) -> dict:
    proc = subprocess.Popen([str(CLI), "replay", str(rec), "--radius", "0.42", "--speed",
                             str(speed), "--web", "127.0.0.1:0", "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = proc.stdout.readline().strip()
        if not url.startswith("http"):
            raise SystemExit(f"server did not start: {proc.stderr.read()}")
        page = browser.new_page(viewport={"width": 1120, "height": 850})
        page.goto(url)
        while not page.evaluate("window.pendulumView && pendulumView.messages > 0"):
            time.sleep(0.02)
        time.sleep(1.0)                                        # past the start-up
        per_second = []
        w0, c0 = time.monotonic(), cpu_seconds(proc.pid)
        m0 = prev = page.evaluate("pendulumView.messages")
        next_mark = w0 + 1.0
        while time.monotonic() < w0 + window:
            time.sleep(max(0.0, next_mark - time.monotonic()))
            now = page.evaluate("pendulumView.messages")
            per_second.append(now - prev)
            prev = now
            next_mark += 1.0
        w1, c1 = time.monotonic(), cpu_seconds(proc.pid)
        m1 = page.evaluate("pendulumView.messages")
        draws = page.evaluate("pendulumView.draws")
        t_shown = page.evaluate("pendulumView.last.t")
        rss = rss_mb(proc.pid)
        page.close()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    wall = w1 - w0
    return {"speed": speed, "window_s": wall, "updates_per_s": (m1 - m0) / wall,
            "min_per_s": min(per_second), "max_per_s": max(per_second),
            "cpu_pct": 100.0 * (c1 - c0) / wall, "rss_mb": rss, "draws": draws,
            "t_shown": t_shown}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speeds", default="1", help="comma-separated speeds (default: 1)")
    ap.add_argument("--window", type=float, default=30.0, help="seconds measured per speed")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rec = demo_recording(args.out)
    from playwright.sync_api import sync_playwright
    rows = []
    with sync_playwright() as pw:
        kwargs = {"executable_path": CHROMIUM} if Path(CHROMIUM).exists() else {}
        browser = pw.chromium.launch(headless=True, args=CHROMIUM_ARGS, **kwargs)
        try:
            for s in args.speeds.split(","):
                rows.append(measure(rec, float(s), args.window, browser))
                print(rows[-1], flush=True)
        finally:
            browser.close()
    lines = ["| speed | window s | updates/s in the browser | lowest / highest 1 s | "
             "server CPU % of a core | server RSS MB |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['speed']:g} | {r['window_s']:.1f} | {r['updates_per_s']:.1f} | "
                     f"{r['min_per_s']} / {r['max_per_s']} | {r['cpu_pct']:.1f} | "
                     f"{r['rss_mb']:.0f} |")
    env = (f"{time.strftime('%Y-%m-%d %H:%M')}, Python {platform.python_version()}, "
           f"{os.cpu_count()} CPUs, {platform.machine()}; recording: the demo "
           f"(501.476 Hz, decimated rows at ~50 Hz)")
    text = "# Web view benchmark\n\n" + env + "\n\n" + "\n".join(lines) + "\n"
    (args.out / "web_results.md").write_text(text)
    print("\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
