"""Both methods on the simulator's scenario families (issue 3), every figure of its acceptance.

Run by hand::

    .venv/bin/python benchmarks/bench_scenarios.py [--seed N[,N...]] [--rates 500,200]
        [--scenarios paper,crane,imperfect,dry,hard] [--methods paper,improved] [--out FILE.md]

With several seeds (the same motion under other noise) the table has a seed column, e.g. the
dry-friction stop over 16 seeds::

    .venv/bin/python benchmarks/bench_scenarios.py --scenarios dry --methods improved \
        --seed 21,22,23,5,7,1,2,3

Prints a Markdown table (and writes it with --out): per scenario, rate and method, the
amplitude RMS error and found fraction over the turning points of at least 5 deg, the median
per-period T error, the error of the average T and of the average delta, the angle RMS from
2 T after release to the stop (all, and where the amplitude is below 5 deg), the stop time
error and the analysis wall time. Scoring is :func:`pendulum_id.sim.evaluate.score`, the same as
the tests use.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from pendulum_id.sim.evaluate import score
from pendulum_id import analyze
from pendulum_id.sim.scenarios import SCENARIOS, scenario
from pendulum_id.sim.simulate import simulate


def _f(x, fmt):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", default="21", help="one seed or several, comma-separated")
    p.add_argument("--methods", default="paper,improved")
    p.add_argument("--rates", default="500,200")
    p.add_argument("--scenarios", default=",".join(SCENARIOS))
    p.add_argument("--out", help="also write the table to this Markdown file")
    args = p.parse_args(argv)
    seeds = [int(s) for s in args.seed.split(",")]
    many = len(seeds) > 1
    head = ("| scenario | Hz | " + ("seed | " if many else "") + "method | amp RMS deg | found | "
            "median T err % | avg T err % | delta err % | angle RMS deg | <5 deg | stop err s | "
            "time s |")
    lines = [head, "|" + "---|" * (13 if many else 12)]
    for name in args.scenarios.split(","):
        for rate in (float(r) for r in args.rates.split(",")):
            for seed in seeds:
                cfg = scenario(name, rate=rate, seed=seed)
                rec, truth = simulate(cfg)
                for method in args.methods.split(","):
                    t0 = time.perf_counter()
                    res = analyze(rec, radius=cfg.radius, method=method)
                    dt = time.perf_counter() - t0
                    s = score(res, truth)
                    a, pr, g, st = s["amplitudes"], s["periods"], s["angle"], s["stop"]
                    lines.append(
                        f"| {name} | {rate:.0f} | " + (f"{seed} | " if many else "")
                        + f"{method} | {_f(a['rms_deg'], '.4f')} | "
                        f"{_f(a['found_fraction'], '.3f')} | "
                        f"{_f(100 * pr['median_rel_error'], '.4f')} | "
                        f"{_f(100 * pr['average_rel_error'], '.4f')} | "
                        f"{_f(100 * pr['delta_rel_error'], '.2f')} | {_f(g['rms_deg'], '.3f')} | "
                        f"{_f(g['rms_small_deg'], '.3f')} | {_f(st['error_s'], '.3f')} | "
                        f"{dt:.2f} |")
                    print(lines[-1], flush=True)
    text = "\n".join(lines)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
