"""``live --phyphox`` against ``emulate --phyphox-serve`` on the real phyphox recordings.

For each gravity-free recording in the shared real-data folder (the harinlee string pendulum
files and the KIT rod, phyphox "Acceleration (without g)"): the recording is served by the
phyphox emulator over 127.0.0.1 at ``--speed``, the server is stopped for ``--outage`` s at
a third of the run and started again on the same port, and ``live --phyphox`` (in this
process, through the CLI) reads it. Printed per file: T (average, left, right) of
``analyze`` of the file and of the live run and their relative difference, the amplitude
count and largest difference, samples served vs received, and the link figures (polls,
failed polls, answers, bytes, NaN points, bad answers, gaps, reconnects), wall time and
polls a second.

    .venv/bin/python benchmarks/bench_phyphox.py [--speed 30] [--outage 0.5] [--data DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import tempfile
import threading
import time
from pathlib import Path

from pendulum_id import analyze
from pendulum_id.cli import main
from pendulum_id.io.readers import read_recording
from pendulum_id.live.phyphox_server import PhyphoxEmulator

FILES = [(f"harinlee_phone_string/l2LongTheta{a}.csv", 0.2585) for a in (5, 15, 25, 45, 60)] + [
    ("kit_p1_phone_rod/data_raw.csv", 0.6285)]


def run_one(path: Path, radius: float, speed: float, outage: float, out: Path) -> dict:
    rec = read_recording(path)
    ref = analyze(path, radius=radius).to_dict()
    emu = PhyphoxEmulator(rec, speed=speed)
    host, port = emu.start()
    wall = rec.duration / speed

    def cut() -> None:
        time.sleep(wall / 3)
        emu.stop()
        time.sleep(outage)
        emu.start()
    th = threading.Thread(target=cut)
    th.start()
    js = out / (path.stem + ".json")
    t0 = time.monotonic()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["live", "--phyphox", f"http://{host}:{port}", "--radius", str(radius),
                   "--json", str(js), "-q", "--reconnect-timeout", "10"])
    elapsed = time.monotonic() - t0
    th.join()
    emu.stop()
    doc = json.loads(js.read_text())
    amps_ref = [a["angle_deg"] for a in ref["amplitudes"]]
    amps = [a["angle_deg"] for a in doc.get("amplitudes", [])]
    return {"file": str(path.relative_to(path.parents[1])), "rc": rc, "ref": ref["period_s"],
            "live": doc.get("period_s"), "n_amp": (len(amps_ref), len(amps)),
            "amp_diff": max((abs(a - b) for a, b in zip(amps_ref, amps)), default=None),
            "served": len(rec), "link": doc["link"], "wall_s": elapsed}


def main_cli() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=30.0)
    ap.add_argument("--outage", type=float, default=0.5)
    ap.add_argument("--data", default=os.environ.get("PENDULUM_ID_REAL_DATA")
                    or str(Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))
    args = ap.parse_args()
    data = Path(args.data)
    with tempfile.TemporaryDirectory() as tmp:
        for rel, radius in FILES:
            path = data / rel
            if not path.is_file():
                print(f"{rel}: absent, skipped")
                continue
            r = run_one(path, radius, args.speed, args.outage, Path(tmp))
            lk = r["link"]
            print(f"{r['file']}: exit {r['rc']}, {r['wall_s']:.2f} s wall, "
                  f"{lk['polls'] / r['wall_s']:.1f} polls/s")
            for side in ("average", "left", "right"):
                a, b = r["ref"][side], r["live"][side]
                print(f"  T {side:7s} analyze {a:.6f} s  live {b:.6f} s  "
                      f"diff {abs(b - a) / a * 100:.5f} %")
            print(f"  amplitudes {r['n_amp'][0]} (analyze) vs {r['n_amp'][1]} (live), "
                  f"largest difference {r['amp_diff']:.5f} deg")
            print(f"  samples served {r['served']}, received {lk['samples']}; polls "
                  f"{lk['polls']} (failed {lk['failed_polls']}), answers {lk['answers']}, "
                  f"bytes {lk['bytes']}, points {lk['points']}, NaN {lk['nan_points']}, "
                  f"duplicates {lk['duplicate_samples']}, bad answers {lk['bad_answers']}, "
                  f"gaps {lk['gaps']}, reconnects {lk['reconnects']}")


if __name__ == "__main__":
    main_cli()
