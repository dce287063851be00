"""The improved method on named hard cases (issue 12's table rows and the test suite's
heavy cases): time in process, amplitudes found, amplitude and angle RMS against the
simulator's truth, the stop's error and the radius used.

Run by hand (no test: it takes about two minutes, and its figures are the method's)::

    .venv/bin/python benchmarks/bench_cases.py [CASE ...]      # all cases by default
    .venv/bin/python benchmarks/bench_cases.py --list

Each case is the paper's pendulum (``paper_demo_config``) or a scenario family of
``pendulum_id.sim.scenarios`` with changes; the radius given is the true one unless the case
says otherwise. Times are wall times of ``analyze()`` alone (the simulation not counted), on
whatever the machine is doing besides: run nothing else meanwhile.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import sys
import time

from pendulum_id import analyze
from pendulum_id.sim.evaluate import score
from pendulum_id.sim.scenarios import scenario
from pendulum_id.sim.simulate import paper_demo_config, simulate

GIVEN = object()        # the true radius


def _paper(**kw):
    return lambda: dc.replace(paper_demo_config(), **kw)


def _family(name, rate=500.0, **kw):
    return lambda: dc.replace(scenario(name, rate=rate, seed=21), **kw)


#: name -> (configuration, radius given: GIVEN for the true one, a number, or None)
CASES = {
    "demo": (_paper(noise=0.03, seed=1), GIVEN),
    "strong-errors-50s": (_paper(duration=50.0, noise=0.03, seed=2016, scale_t=0.03,
                                 scale_n=-0.03, misalignment_deg=3.0, bias_t=0.08, bias_n=-0.06,
                                 bias_drift_t=0.05, bias_drift_n=-0.05, viscous=0.05), GIVEN),
    "strong-errors-130s": (_paper(noise=0.03, seed=6, scale_t=0.03, scale_n=-0.03,
                                  misalignment_deg=3.0, bias_t=0.08, bias_n=-0.06,
                                  bias_drift_t=0.05, bias_drift_n=-0.05), GIVEN),
    "radius-0.46-for-0.42": (_paper(duration=30.0, noise=0.03, seed=2016), 0.46),
    "radius-0.35-for-0.42": (_paper(duration=30.0, noise=0.03, seed=2016), 0.35),
    "radius-0.25-for-0.2": (_paper(duration=30.0, noise=0.03, seed=2016, radius=0.2), 0.25),
    "radius-none": (_paper(duration=30.0, noise=0.03, seed=2016), None),
    "air-50deg": (_paper(phi0_deg=-50.0, viscous=0.0, quadratic=0.15, noise=0.03, seed=3),
                  GIVEN),
    "air-60deg": (_paper(phi0_deg=-60.0, viscous=0.005, quadratic=0.08, noise=0.03, seed=4),
                  GIVEN),
    # air drag that takes a third to a half of the release in the first half swing
    "air-85deg-c0.3": (_paper(phi0_deg=-85.0, viscous=0.0, quadratic=0.3, noise=0.03, seed=6),
                       GIVEN),
    "air-70deg-c0.5": (_paper(phi0_deg=70.0, viscous=0.0, quadratic=0.5, noise=0.03, seed=6),
                       GIVEN),
    "heavy-viscous-dry": (_paper(viscous=0.1, dry=0.05, noise=0.03, seed=5), GIVEN),
    **{f"{n}-{int(r)}Hz": (_family(n, r), GIVEN) for n in ("paper", "crane", "imperfect", "dry",
                                                          "hard") for r in (500.0, 200.0)},
    "hard-below-5deg": (_family("hard", viscous=0.02, duration=200.0), GIVEN),
    "hard-faded": (_family("hard", 200.0, viscous=0.03, duration=130.0), GIVEN),
    "crane-dry": (_family("crane", viscous=0.004, dry=0.01), GIVEN),
    "imperfect-dry": (_family("imperfect", 200.0, phi0_deg=-20.0, viscous=0.005, dry=0.05,
                              duration=90.0), GIVEN),
    "dry-200Hz-seed7": (lambda: scenario("dry", rate=200.0, seed=7), GIVEN),
    "dry-500Hz-seed5": (lambda: scenario("dry", rate=500.0, seed=5), GIVEN),
}


def run_case(name: str) -> dict:
    """One case: its figures (or the error it raised)."""
    make, given = CASES[name]
    cfg = make()
    radius = cfg.radius if given is GIVEN else given
    rec, truth = simulate(cfg)
    w = time.perf_counter()
    try:
        res = analyze(rec, radius=radius)
    except Exception as exc:        # noqa: BLE001 - a benchmark reports, it does not stop
        return {"case": name, "error": f"{type(exc).__name__}: {exc}",
                "time_s": round(time.perf_counter() - w, 2)}
    wall = time.perf_counter() - w
    s = score(res, truth)
    stop = s.get("stop", {}).get("error_s")
    return {"case": name, "duration_s": cfg.duration, "time_s": round(wall, 2),
            "found": round(s["amplitudes"]["found_fraction"], 3),
            "amp_rms_deg": round(s["amplitudes"]["rms_deg"], 4),
            "angle_rms_deg": round(s["angle"]["rms_deg"], 4),
            "stop_error_s": None if stop is None else round(stop, 4),
            "radius_m": round(res.details["radius"]["estimate_m"], 4),
            "warnings": len(res.warnings)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cases", nargs="*", help="cases to run (all by default)")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--json", metavar="OUT.json", help="also write the rows as JSON")
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(CASES))
        return 0
    unknown = [c for c in args.cases if c not in CASES]
    if unknown:
        print(f"bench_cases: unknown case(s) {', '.join(unknown)} (see --list)",
              file=sys.stderr)
        return 2
    rows = []
    print("| case | s of data | analyze s | found | amplitude RMS deg | angle RMS deg "
          "| stop error s | radius m | warnings |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name in args.cases or CASES:
        r = run_case(name)
        rows.append(r)
        if "error" in r:
            print(f"| {name} | | {r['time_s']} | {r['error']} | | | | | |", flush=True)
            continue
        print(f"| {name} | {r['duration_s']:g} | {r['time_s']} | {r['found']} | "
              f"{r['amp_rms_deg']} | {r['angle_rms_deg']} | {r['stop_error_s']} | "
              f"{r['radius_m']} | {r['warnings']} |", flush=True)
    print(f"\ntotal analyze time: {sum(r['time_s'] for r in rows):.1f} s over {len(rows)} cases")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
