"""The command line: ``pendulum-id analyze | simulate | demo``.

Errors in the input end the run with one line on stderr and exit status 2, no traceback, and
no output file left behind.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Sequence

from . import __version__
from .errors import NoSwingError, ParameterError, PendulumIdError
from .kalman import KalmanConfig, PAPER_Q_N, PAPER_Q_T, PAPER_R
from .live import add_live_parsers
from .pipeline import METHODS, AnalysisConfig, analyze
from .readers import read_recording
from .report import add_view_parsers
from .sinks import StagedOutputs, angle_writer, format_tables, json_writer

EXIT_BAD_INPUT = 2


def _add_analysis_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("analysis")
    g.add_argument("--radius", type=float, metavar="M",
                   help="distance of the sensor from the pivot (m); needed for the angular "
                        "velocity at the bottom (eq. 2) and to derive the a_t polarity")
    g.add_argument("--method", choices=METHODS, default="improved",
                   help="identification method (default: %(default)s)")
    g.add_argument("--tangential-sign", type=int, choices=(1, -1), metavar="{1,-1}",
                   help="override the a_t polarity: the side of a turning point is the sign of "
                        "SIGN*a_t (default: derived from the period and the radius)")
    g.add_argument("--mode1-threshold", type=float, default=10.0, metavar="DEG",
                   help="amplitudes at least this large are predicted in mode 1 "
                        "(default: %(default)s deg)")
    g.add_argument("--decimation", type=int, default=10, metavar="N",
                   help="decimation factor after the Kalman filter (default: %(default)s)")
    g.add_argument("--decimation-mode", choices=("mean", "pick"), default="mean",
                   help="mean of each run of N samples, or every N-th sample as the paper "
                        "(default: %(default)s)")
    g.add_argument("--q-t", type=float, default=PAPER_Q_T, metavar="Q",
                   help="Kalman process noise on a_t (default: the paper's %(default)s)")
    g.add_argument("--q-n", type=float, default=PAPER_Q_N, metavar="Q",
                   help="Kalman process noise on a_n (default: the paper's %(default)s)")
    g.add_argument("--r", type=float, default=PAPER_R, metavar="R",
                   help="Kalman measurement noise, both axes (default: the paper's %(default)s)")


def _add_reading_options(p: argparse.ArgumentParser) -> None:
    """REC and how to read it (shared by analyze, compare, report, replay)."""
    p.add_argument("recording", metavar="REC", help="the recording file")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate; required when the file has no time column")
    p.add_argument("--columns", metavar="T,AT,AN",
                   help="column names to use (two names: no time column)")
    p.add_argument("--calibration", metavar="FILE",
                   help="TOML or JSON calibration of raw counts (per-axis offset, counts_per_g)")
    p.add_argument("--format", choices=("text", "counts", "phyphox", "mbient"),
                   help="force the file format (default: detected)")
    p.add_argument("--kind", choices=("specific_force", "linear_acceleration", "angular_rate"),
                   help="what the file holds (default: detected from the header)")
    p.add_argument("--gravity", choices=("included", "removed"),
                   help="accelerations with gravity included or removed (default: detected)")
    p.add_argument("--axes", metavar="T[,N]",
                   help="axes of a three-axis file: tangential (or rotation) and radial, "
                        "e.g. x or -x,y (default: principal components)")


def _add_output_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--json", metavar="OUT.json", help="write the JSON summary")
    g.add_argument("--angle-out", metavar="OUT.csv",
                   help="write the angle course t,phi_deg,omega_rad_s,epsilon_rad_s2,mode")
    g.add_argument("--plots", metavar="DIR", help="write the figures (PNG) into DIR")
    g.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def _analysis_config(args: argparse.Namespace, sample_rate: float) -> AnalysisConfig:
    return AnalysisConfig(
        sample_rate=sample_rate, radius=args.radius, method=args.method,
        tangential_sign=args.tangential_sign, mode1_threshold_deg=args.mode1_threshold,
        decimation=args.decimation, decimation_mode=args.decimation_mode,
        kalman=KalmanConfig(q_t=args.q_t, q_n=args.q_n, r_t=args.r, r_n=args.r))


def _check_radius(args: argparse.Namespace, name: str) -> None:
    if args.method == "improved" and args.radius is None:
        raise ParameterError(f"{name}: the improved method needs the sensor's distance from "
                             "the pivot: give --radius M (or use --method paper)")


def _apply_kind(recording, args: argparse.Namespace):
    """The --kind / --gravity / --axes overrides (kinds.apply_kind)."""
    if any(getattr(args, k, None) for k in ("kind", "gravity", "axes")):
        from .kinds import apply_kind
        recording = apply_kind(recording, getattr(args, "kind", None),
                               getattr(args, "axes", None), getattr(args, "gravity", None))
    return recording


def _run_freeswing(recording, args: argparse.Namespace, name: str):
    """Gravity-free or gyroscope data: the free-swing analysis (freeswing.py)."""
    from .freeswing import analyze_freeswing
    from .sinks import json_writer as _jw
    kind = recording.meta.get("kind")
    for opt in ("angle_out", "plots"):
        if getattr(args, opt, None):
            raise ParameterError(f"{name}: --{opt.replace('_', '-')} is not available yet for "
                                 f"{kind} recordings (only --json)")
    config = AnalysisConfig(sample_rate=recording.sample_rate, radius=args.radius)
    try:
        result = analyze_freeswing(recording, config=config)
    except NoSwingError as exc:
        raise NoSwingError(f"no swing found in {name}: {exc}") from None
    with StagedOutputs() as out:
        if args.json:
            out.add(args.json, _jw(result.to_dict()))
    if not args.quiet:
        from .freeswing import format_summary
        print(format_summary(result))
    return result


def _run_analysis(recording, args: argparse.Namespace, name: str):
    recording = _apply_kind(recording, args)
    if recording.meta.get("kind", "specific_force") != "specific_force":
        return _run_freeswing(recording, args, name)
    if "axes" in recording.meta and not args.quiet:
        ax = recording.meta["axes"]
        print(f"detected: format {recording.meta.get('format')}, kind specific_force "
              f"({recording.meta.get('kind_source')}), tangential {ax['tangential_label']}, "
              f"radial {ax.get('radial_label', '-')} ({ax['source']})")
    _check_radius(args, name)
    config = _analysis_config(args, recording.sample_rate)
    try:
        result = analyze(recording, config)
    except NoSwingError as exc:
        raise NoSwingError(f"no swing found in {name}: {exc}") from None
    with StagedOutputs() as out:              # all the outputs, or none of them
        if args.json:
            out.add(args.json, json_writer(result.to_dict()))
        if args.angle_out:
            out.add(args.angle_out, angle_writer(result.course))
        if getattr(args, "plots", None):
            from .plots import stage_plots
            stage_plots(out, result, args.plots, getattr(args, "truth", None), recording)
    if not args.quiet:
        print(format_tables(result))
    return result


def cmd_analyze(args: argparse.Namespace) -> int:
    rec = read_recording(args.recording, rate=args.rate, columns=args.columns,
                         calibration=args.calibration, fmt=args.format)
    _run_analysis(rec, args, args.recording)
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from .simulate import SimulationConfig, csv_writer, simulate, truth_writer
    fields = {f.name: getattr(args, f.name) for f in dataclasses.fields(SimulationConfig)}
    rec, truth = simulate(SimulationConfig(**fields))
    with StagedOutputs() as out:              # the recording and its truth, or neither
        out.add(args.output, csv_writer(rec, counts=args.counts))
        if args.truth:
            out.add(args.truth, truth_writer(truth))
    if not args.quiet:
        print(f"{args.output}: {len(rec)} samples, {rec.duration:.2f} s at "
              f"{rec.sample_rate:.3f} Hz, {len(truth.turning_points)} turning points"
              + (f"; truth in {args.truth}" if args.truth else ""))
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    rec = read_recording(args.recording, rate=args.rate, columns=args.columns,
                         calibration=args.calibration, fmt=args.format)
    args.method = "improved"
    _check_radius(args, args.recording)
    truth = None
    if args.truth:
        from .simulate import load_truth
        truth = load_truth(args.truth)
    results = {}
    for method in ("paper", "improved"):
        args.method = method
        config = _analysis_config(args, rec.sample_rate)
        try:
            results[method] = analyze(rec, config)
        except NoSwingError as exc:
            raise NoSwingError(f"no swing found in {args.recording}: {exc}") from None
    print(format_comparison(results["paper"], results["improved"], truth))
    return 0


def format_comparison(paper, improved, truth=None) -> str:
    """Paper vs improved side by side (and the truth, when known)."""
    from .evaluate import score
    rows = []
    dp, di = paper.to_dict(), improved.to_dict()

    def f(x, fmt):
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) \
            else format(x, fmt)
    head = f"{'':34} {'paper':>12} {'improved':>12}" + (f" {'truth':>12}" if truth else "")
    rows.append(head)
    sp = score(paper, truth) if truth else None
    si = score(improved, truth) if truth else None
    tv = lambda key: (si["periods"][key] if truth else None)       # noqa: E731
    lines = [
        ("T average [s]", dp["period_s"]["average"], di["period_s"]["average"], ".5f", None),
        ("delta average [1/s]", dp["delta_per_s"]["average"], di["delta_per_s"]["average"],
         ".6f", None),
        ("amplitudes found", len(dp["amplitudes"]), len(di["amplitudes"]), "d",
         sp["amplitudes"]["true"] if truth else None),
        ("periods identified", len(dp["periods"]), len(di["periods"]), "d",
         sp["periods"]["true"] if truth else None),
        ("release [s]", dp["release_t"], di["release_t"], ".3f",
         truth.release_t if truth else None),
        ("stop [s]", dp["stop_t"], di["stop_t"], ".3f", truth.stop_t if truth else None),
    ]
    for label, a, b, fmt, t in lines:
        rows.append(f"{label:34} {f(a, fmt):>12} {f(b, fmt):>12}"
                    + (f" {f(t, fmt):>12}" if truth else ""))
    if truth:
        for label, key, sub, fmt in (
                ("amplitude RMS error (>=5 deg) [deg]", "amplitudes", "rms_deg", ".4f"),
                ("amplitudes found (>=5 deg)", "amplitudes", "found_fraction", ".3f"),
                ("median period error [%]", "periods", "median_rel_error", ".4f"),
                ("average period error [%]", "periods", "average_rel_error", ".4f"),
                ("average delta error [%]", "periods", "delta_rel_error", ".3f"),
                ("angle RMS error [deg]", "angle", "rms_deg", ".3f"),
                ("angle RMS error below 5 deg [deg]", "angle", "rms_small_deg", ".3f"),
                ("stop time error [s]", "stop", "error_s", ".3f")):
            a, b = sp[key][sub], si[key][sub]
            if "[%]" in label:
                a, b = 100 * a, 100 * b
            rows.append(f"{label:34} {f(a, fmt):>12} {f(b, fmt):>12}")
        label = "true average period [s]"
        rows.append(f"{label:34} {'':>12} {f(tv('average_s'), '.5f'):>12} "
                    f"{f(tv('true_average_s'), '.5f'):>12}")
    return "\n".join(rows)


def cmd_demo(args: argparse.Namespace) -> int:
    from .simulate import paper_demo_config, simulate
    cfg = paper_demo_config()
    if not args.quiet:
        print(f"demo: the paper's laboratory pendulum, simulated (phi0 = {cfg.phi0_deg:g} deg, "
              f"L_eq = {cfg.length_eq:g} m, r = {cfg.radius:g} m, viscous damping "
              f"{cfg.viscous:g} 1/s, noise {cfg.noise:g} m/s^2, {cfg.rate:g} Hz, "
              f"{cfg.duration:g} s, seed {cfg.seed})\n")
    rec, truth = simulate(cfg)
    args.radius = cfg.radius
    args.truth = truth                        # drawn in the angle figure with --plots
    result = _run_analysis(rec, args, "the demo recording")
    if not args.quiet:
        print("\n" + compare_with_truth(result, truth))
    return 0


def compare_with_truth(result, truth) -> str:
    """A few lines: the result against the simulator's truth (see :func:`evaluate.score`)."""
    from .evaluate import score
    s = score(result, truth)
    a, p, g = s["amplitudes"], s["periods"], s["angle"]
    return "\n".join([
        "against the simulator's truth (turning points of 5 deg and more):",
        f"  amplitudes: {a['found']} of {a['true']} found, RMS error {a['rms_deg']:.3f} deg, "
        f"max {a['max_deg']:.3f} deg",
        f"  period: {p['average_s']:.5f} s identified, {p['true_average_s']:.5f} s true "
        f"(median error per period {100 * p['median_rel_error']:.3f} %)",
        f"  delta: {p['delta_per_s']:.5f} 1/s identified, {p['true_delta_per_s']:.5f} 1/s true",
        f"  angle course: RMS error {g['rms_deg']:.3f} deg from 2 T after release",
    ])


def _add_simulation_options(p: argparse.ArgumentParser) -> None:
    from .simulate import SimulationConfig
    g = p.add_argument_group("simulation (defaults: the paper's laboratory pendulum)")
    for f in dataclasses.fields(SimulationConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            g.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default)
        else:
            typ = int if f.type in (int, "int") else float
            g.add_argument(flag, type=typ, default=f.default, metavar="X",
                           help=f"(default: {f.default})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pendulum-id",
        description="Identify the oscillation of a pendulum from a dual-axis accelerometer: "
                    "amplitudes, period, damping, predicted course.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("analyze", help="analyse a recorded file",
                       description="Analyse a recording: CSV/whitespace text with a header "
                                   "(t, a_t, a_n in s and m/s^2) or raw ADIS16006 counts.")
    _add_reading_options(p)
    p.add_argument("--truth", metavar="FILE",
                   help="the simulator's truth (from `simulate --truth`), drawn in --plots")
    _add_analysis_options(p)
    _add_output_options(p)
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("simulate", help="simulate a recording with known truth",
                       description="Simulate the nonlinear physical pendulum and its sensor.")
    p.add_argument("output", metavar="OUT.csv", help="the recording to write")
    p.add_argument("--truth", metavar="OUT.json", help="write the truth (turning points, "
                   "release, stop, the angle at every sample)")
    p.add_argument("--counts", action="store_true", help="write raw ADIS16006 counts")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_simulation_options(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("compare", help="paper vs improved method side by side",
                       description="Analyse a recording with both methods and print them side "
                                   "by side; with --truth, against the simulator's truth too.")
    _add_reading_options(p)
    p.add_argument("--truth", metavar="FILE", help="the simulator's truth (simulate --truth)")
    _add_analysis_options(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("demo", help="analyse the built-in example (the paper's pendulum)",
                       description="Simulate the paper's laboratory pendulum with a fixed "
                                   "seed and analyse it.")
    _add_analysis_options(p)
    _add_output_options(p)
    p.set_defaults(func=cmd_demo)
    add_view_parsers(sub)
    add_live_parsers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pendulum-id`` command; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except PendulumIdError as exc:
        print(f"pendulum-id: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("pendulum-id: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
