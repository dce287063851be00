"""The improved method over seeded random scenarios far outside its own families (issue 12).

Run by hand (it is no test: it takes minutes, and its figures are the method's, not a gate)::

    .venv/bin/python benchmarks/bench_sweep.py [--n 200] [--seed 0] [--quick] [--out FILE.md]
                                               [--workers N] [--only 3,17,110] [--mid-swing]

Each scenario is drawn at random from wide ranges: release 3-85 deg either side, L_eq 0.1-10 m
(log-uniform), r/L_eq 0.5-1.3, damping viscous / air drag / dry friction or a mix of them,
50-1000 Hz, noise 0.005-0.1 m/s^2, gains +-5 %, misalignment +-5 deg, biases and drifts to
0.1 m/s^2, jitter, time stamps rounded to a logger's resolution, bursts of lost samples,
spikes, vibration, and the radius given exactly, 10-50 % off, or not at all. ``--quick``
simulates 30 s instead of 130 s.

Prints, per figure, the median, the 95th percentile, the worst and the scenario of the worst;
the crashes and refusals (with their messages), the results whose last fit did not
converge (it stopped on refused steps); and the RMS of the z-scores (error divided
by the reported standard error) of the amplitudes, periods and delta, pooled over every
scenario and, per scenario, its median, 95th percentile and worst (each scenario's line on
stderr ends with its own three). ``--mid-swing`` starts each recording 1-3 periods after
its release (a crane's log, a run recorded late: no hold in the data). ``--only`` runs the
scenarios named (of those ``--n``
draws), e.g. the worst of an earlier sweep. Times are scaled to
130 s of recording (the fit works on 10 ms bins, so above 100 Hz the rate matters little) and
are wall times on whatever the machine is doing besides.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace

import numpy as np

from pendulum_id import analyze
from pendulum_id.core.errors import NoSwingError, PendulumIdError
from pendulum_id.core.recording import Recording
from pendulum_id.sim.evaluate import score
from pendulum_id.sim.simulate import SimulationConfig, simulate


def draw(rng: np.random.Generator, duration: float) -> tuple[SimulationConfig, dict]:
    """One random scenario: the simulator's configuration and what the analysis is told."""
    L = float(10 ** rng.uniform(-1.0, 1.0))
    g = 9.80665
    w02 = g / L
    law = rng.choice(["viscous", "air", "dry", "viscous+air", "viscous+dry", "air+dry",
                      "all"])
    viscous = float(10 ** rng.uniform(-2.7, -1.0)) if "viscous" in law or law == "all" else 0.0
    quadratic = float(rng.uniform(0.01, 0.2)) if "air" in law or law == "all" else 0.0
    # dry friction as the angle it takes a half swing (2 mu/omega0^2): 0.01-0.3 deg
    dry = (0.5 * w02 * math.radians(float(10 ** rng.uniform(-2.0, -0.5)))
           if "dry" in law or law == "all" else 0.0)
    if law == "dry":
        viscous = 0.002                 # a little viscous damping is in every real pivot
    rate = float(10 ** rng.uniform(math.log10(50.0), 3.0))
    cfg = SimulationConfig(
        phi0_deg=float(rng.choice([-1, 1]) * rng.uniform(3.0, 85.0)),
        length_eq=L, radius=L * float(rng.uniform(0.5, 1.3)),
        viscous=viscous, quadratic=quadratic, dry=dry,
        hold=float(rng.uniform(0.5, 3.0)), duration=duration, rate=rate,
        noise=float(10 ** rng.uniform(math.log10(0.005), -1.0)),
        bias_t=float(rng.uniform(-0.1, 0.1)), bias_n=float(rng.uniform(-0.1, 0.1)),
        bias_drift_t=float(rng.uniform(-0.1, 0.1)), bias_drift_n=float(rng.uniform(-0.1, 0.1)),
        scale_t=float(rng.uniform(-0.05, 0.05)), scale_n=float(rng.uniform(-0.05, 0.05)),
        misalignment_deg=float(rng.uniform(-5.0, 5.0)),
        vibration=float(rng.uniform(0.0, 0.3)),
        vibration_hz=float(rng.uniform(15.0, max(16.0, 0.4 * rate))),
        jitter=float(rng.uniform(0.0, 0.1 / rate)),
        loss=float(rng.uniform(0.0, 0.03)), loss_burst=float(rng.uniform(1.0, 30.0)),
        spikes=float(rng.uniform(0.0, 0.001)), spike_size=float(rng.uniform(5.0, 30.0)),
        quantize=bool(rng.random() < 0.5),
        seed=int(rng.integers(0, 2 ** 31)))
    u = rng.random()
    if u < 0.4:
        given = cfg.radius
    elif u < 0.7:
        given = cfg.radius * (1.0 + float(rng.choice([-1, 1]) * rng.uniform(0.1, 0.5)))
    else:
        given = None
    # the logger's time resolution: at most a fifth of the sample interval
    resolution = float(rng.choice([1e-6, 1e-4, 1e-3]))
    if resolution > 0.2 / rate:
        resolution = 1e-6
    return cfg, {"radius": given, "law": str(law), "resolution": resolution}


def z_scores(res, truth) -> dict[str, list[float]]:
    """Errors over the reported standard errors: amplitudes (>= 5 deg), periods, delta."""
    out: dict[str, list[float]] = {"amplitudes": [], "periods": [], "delta": []}
    unc = (res.details or {}).get("uncertainties") or {}
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    if len(tt) < 3:
        return out
    tol = float(np.median(np.diff(tt))) / 4
    se_a = unc.get("amplitudes_se_deg") or []
    for tp, se in zip(res.turning_points, se_a):
        k = int(np.argmin(np.abs(tt - tp.t)))
        if abs(tt[k] - tp.t) < tol and abs(ta[k]) >= math.radians(5.0) and se > 0 \
                and ta[k] * tp.angle > 0:
            out["amplitudes"].append(math.degrees(tp.angle - ta[k]) / se)
    se_p = unc.get("periods_se_s") or []
    for p, se in zip(res.periods, se_p):
        k = int(np.argmin(np.abs(tt - p.t)))
        if abs(tt[k] - p.t) < tol and k + 2 < len(tt) and se > 0 \
                and min(abs(ta[k]), abs(ta[k + 2])) >= math.radians(5.0):
            out["periods"].append((p.period - (tt[k + 2] - tt[k])) / se)
    s = score(res, truth)["periods"]
    d_se = ((unc.get("table2") or {}).get("delta_per_s") or {}).get("average")
    if d_se and math.isfinite(s["delta_per_s"]) and math.isfinite(s["true_delta_per_s"]):
        out["delta"].append((s["delta_per_s"] - s["true_delta_per_s"]) / d_se)
    return out


def right_sides(res, truth) -> float:
    """The share of the result's turning points (those within a quarter period of a true one
    of 1 deg and more) on the true one's side: 0 where every side is the mirror's; NaN
    without any."""
    tt, ta = truth.turning_points[:, 0], truth.turning_points[:, 1]
    if len(tt) < 2:
        return math.nan
    tol = float(np.median(np.diff(tt))) / 2
    same = []
    for tp in res.turning_points:
        k = int(np.argmin(np.abs(tt - tp.t)))
        if abs(tt[k] - tp.t) < tol and abs(ta[k]) >= math.radians(1.0):
            same.append(ta[k] * tp.angle > 0)
    return float(np.mean(same)) if same else math.nan


def run_one(i: int, seed: int, duration: float, mid_swing: bool = False) -> dict:
    """Scenario ``i`` of the sweep seeded ``seed``: its figures, or the error it raised.
    ``mid_swing``: the recording starts 1-3 periods after the release (drawn), no hold in it,
    and the truth's turning points are those after its start."""
    rng = np.random.default_rng([seed, i])
    cfg, told = draw(rng, duration)
    if mid_swing:
        period = 2.0 * math.pi / cfg.omega0
        start = cfg.hold + float(np.random.default_rng([seed, i, 1]).uniform(1.0, 3.0)) * period
        cfg = replace(cfg, duration=duration + start)
    rec, truth = simulate(cfg)
    t = np.round(rec.t / told["resolution"]) * told["resolution"]
    keep = np.concatenate([[True], np.diff(t) > 0])     # a logger drops a repeated stamp
    if mid_swing:
        keep &= rec.t >= start
        tps = truth.turning_points
        truth = replace(truth, turning_points=tps[tps[:, 0] > start + 0.05 * period])
    rec = Recording(t[keep], rec.a_t[keep], rec.a_n[keep], rec.sample_rate, dict(rec.meta))
    row = {"i": i, "cfg": cfg, "told": told}
    w = time.perf_counter()
    try:
        res = analyze(rec, radius=told["radius"])
    except NoSwingError as e:
        row["refused"] = str(e)
        return row
    except PendulumIdError as e:
        row["refused"] = f"{type(e).__name__}: {e}"
        return row
    except Exception as e:                  # noqa: BLE001 - a crash is a figure here
        row["crash"] = f"{type(e).__name__}: {e}"
        return row
    row["time"] = (time.perf_counter() - w) * 130.0 / duration
    s = score(res, truth)
    row["amp_rms"] = s["amplitudes"]["rms_deg"]
    row["found"] = s["amplitudes"]["found_fraction"]
    row["angle_rms"] = s["angle"]["rms_deg"]
    row["T_median"] = s["periods"]["median_rel_error"]
    row["delta"] = s["periods"]["delta_rel_error"]
    fig = (res.details or {}).get("radius") or {}
    if told["radius"] is None and fig.get("estimate_m"):
        row["radius"] = abs(fig["estimate_m"] - cfg.radius) / cfg.radius
    row["z"] = z_scores(res, truth)
    row["sides"] = right_sides(res, truth)
    row["warnings"] = len(res.warnings)
    row["unconverged"] = not ((res.details or {}).get("fit") or {}).get("converged", True)
    return row


def describe(row: dict) -> str:
    """A scenario in one line: what matters to tell it again."""
    c, told = row["cfg"], row["told"]
    r = "none" if told["radius"] is None else f"{told['radius']:.3g}"
    return (f"#{row['i']}: phi0 {c.phi0_deg:.1f} deg, L_eq {c.length_eq:.3g} m, r {c.radius:.3g} "
            f"m (given {r}), {told['law']} (b {c.viscous:.3g}, c {c.quadratic:.3g}, mu "
            f"{c.dry:.3g}), {c.rate:.0f} Hz, noise {c.noise:.3g}")


FIGURES = (("amp_rms", "amplitude RMS [deg]", 1.0, ".3f"),
           ("found", "amplitudes >= 5 deg found [share]", 1.0, ".3f"),
           ("angle_rms", "angle RMS [deg]", 1.0, ".3f"),
           ("T_median", "per-period T error, median [%]", 100.0, ".4f"),
           ("delta", "delta error [%]", 100.0, ".2f"),
           ("radius", "radius error where not given [%]", 100.0, ".3f"),
           ("time", "time per 130 s of recording [s]", 1.0, ".2f"))


def scenario_z(row: dict, name: str) -> float:
    """The RMS of one scenario's z-scores of figure ``name`` (NaN without any)."""
    z = np.asarray(row.get("z", {}).get(name, []), float)
    z = z[np.isfinite(z)]
    return float(np.sqrt(np.mean(z ** 2))) if len(z) else math.nan


def summary(rows: list[dict]) -> str:
    """The Markdown table of the sweep."""
    lines = ["| figure | n | median | 95 % | worst | worst scenario |",
             "|---|---|---|---|---|---|"]
    for key, label, scale, fmt in FIGURES:
        vals = [(r[key], r) for r in rows if key in r and r[key] is not None
                and math.isfinite(r[key])]
        if not vals:
            lines.append(f"| {label} | 0 | - | - | - | - |")
            continue
        x = np.array([v for v, _ in vals]) * scale
        worst_i = int(np.argmin(x)) if key == "found" else int(np.argmax(x))
        p95 = np.percentile(x, 5 if key == "found" else 95)
        lines.append(f"| {label} | {len(x)} | {format(np.median(x), fmt)} | "
                     f"{format(p95, fmt)} | {format(x[worst_i], fmt)} | "
                     f"{describe(vals[worst_i][1])} |")
    # the z-scores pooled over every scenario (the median column), and per scenario: the
    # median, 95th percentile and worst of the scenarios' own z RMS
    for name in ("amplitudes", "periods", "delta"):
        per = [(scenario_z(r, name), r) for r in rows if "z" in r]
        per = [(v, r) for v, r in per if math.isfinite(v)]
        z = np.concatenate([np.asarray(r["z"][name], float) for r in rows if "z" in r]
                           or [np.zeros(0)])
        z = z[np.isfinite(z)]
        rms = float(np.sqrt(np.mean(z ** 2))) if len(z) else math.nan
        if per and name != "delta":
            x = np.array([v for v, _ in per])
            k = int(np.argmax(x))
            lines.append(f"| z-score RMS, {name} (target 0.7-1.5): pooled; per scenario "
                         f"median / 95 % / worst | {len(z)} | {rms:.2f} | "
                         f"{np.median(x):.2f} / {np.percentile(x, 95):.2f} | {x[k]:.2f} | "
                         f"{describe(per[k][1])} |")
        else:
            lines.append(f"| z-score RMS, {name} (target 0.7-1.5) | {len(z)} | {rms:.2f} | | | |")
    bad = [r for r in rows if "crash" in r or "refused" in r]
    sides = [r["sides"] for r in rows if math.isfinite(r.get("sides", math.nan))]
    lines.append("")
    lines.append(f"sides: {sum(x >= 0.9 for x in sides)} of {len(sides)} results with 90 % "
                 f"and more of their turning points on the true side, "
                 f"{sum(x <= 0.1 for x in sides)} with 10 % and less (the mirror)")
    lines.append(f"{len(rows)} scenarios, {sum('crash' in r for r in rows)} crashes, "
                 f"{sum('refused' in r for r in rows)} refusals, "
                 f"{sum(r.get('warnings', 0) > 0 for r in rows)} results with warnings, "
                 f"{sum(r.get('unconverged', False) for r in rows)} whose last fit did not "
                 "converge")
    for r in bad:
        lines.append(f"- {describe(r)}: {r.get('crash') or r.get('refused')}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=200, help="number of scenarios (default 200)")
    p.add_argument("--seed", type=int, default=0, help="seed of the draw (default 0)")
    p.add_argument("--quick", action="store_true", help="30 s recordings instead of 130 s")
    p.add_argument("--out", help="also write the table to this Markdown file")
    p.add_argument("--workers", type=int, default=1,
                   help="scenarios run at once in worker processes (default 1: the times are "
                        "then those of one core; more share the machine's cores)")
    p.add_argument("--only", help="comma-separated scenario numbers to run (of the --n drawn), "
                   "e.g. the worst ones of an earlier sweep")
    p.add_argument("--mid-swing", action="store_true",
                   help="each recording starts 1-3 periods after the release (a crane's log, "
                        "a run recorded late): no hold in the data")
    args = p.parse_args(argv)
    duration = 30.0 if args.quick else 130.0
    ids = list(range(args.n)) if not args.only else [int(x) for x in args.only.split(",")]
    rows = []
    if args.workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        pool = ProcessPoolExecutor(args.workers)
        results = pool.map(run_one, ids, [args.seed] * len(ids), [duration] * len(ids),
                           [args.mid_swing] * len(ids))
    else:
        pool = None
        results = (run_one(i, args.seed, duration, args.mid_swing) for i in ids)
    for row in results:
        rows.append(row)
        done = ("crash: " + row["crash"]) if "crash" in row else (
            ("refused: " + row["refused"]) if "refused" in row else
            f"amp {row['amp_rms']:.3f} deg, angle {row['angle_rms']:.3f} deg, "
            f"{row['time']:.1f} s, sides {row['sides']:.2f}, "
            f"z {scenario_z(row, 'amplitudes'):.2f} / "
            f"{scenario_z(row, 'periods'):.2f} / {scenario_z(row, 'delta'):.2f}"
            + (", not converged" if row.get("unconverged") else ""))
        print(f"{describe(row)} -> {done}", file=sys.stderr, flush=True)
    if pool is not None:
        pool.shutdown()
    table = summary(rows)
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
