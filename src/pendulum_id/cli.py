"""The command line: ``pendulum-id analyze | simulate | demo``.

Errors in the input end the run with one line on stderr and exit status 2, no traceback, and
no output file left behind.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence

from . import __version__
from .errors import NoSwingError, PendulumIdError
from .kalman import KalmanConfig, PAPER_Q_N, PAPER_Q_T, PAPER_R
from .pipeline import METHODS, AnalysisConfig, analyze
from .readers import read_recording
from .sinks import StagedOutputs, angle_writer, format_tables, json_writer

EXIT_BAD_INPUT = 2


def _add_analysis_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("analysis")
    g.add_argument("--radius", type=float, metavar="M",
                   help="distance of the sensor from the pivot (m); needed for the angular "
                        "velocity at the bottom (eq. 2) and to derive the a_t polarity")
    g.add_argument("--method", choices=METHODS, default="paper",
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


def _add_output_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("output")
    g.add_argument("--json", metavar="OUT.json", help="write the JSON summary")
    g.add_argument("--angle-out", metavar="OUT.csv",
                   help="write the angle course t,phi_deg,omega_rad_s,epsilon_rad_s2,mode")
    g.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def _analysis_config(args: argparse.Namespace, sample_rate: float) -> AnalysisConfig:
    return AnalysisConfig(
        sample_rate=sample_rate, radius=args.radius, method=args.method,
        tangential_sign=args.tangential_sign, mode1_threshold_deg=args.mode1_threshold,
        decimation=args.decimation, decimation_mode=args.decimation_mode,
        kalman=KalmanConfig(q_t=args.q_t, q_n=args.q_n, r_t=args.r, r_n=args.r))


def _run_analysis(recording, args: argparse.Namespace, name: str):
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
    result = _run_analysis(rec, args, "the demo recording")
    if not args.quiet:
        print("\n" + compare_with_truth(result, truth))
    return 0


def compare_with_truth(result, truth) -> str:
    """A few lines: the result against the simulator's truth."""
    import math

    import numpy as np
    tp_t = np.array([t for t, _ in truth.turning_points])
    tp_a = np.degrees([a for _, a in truth.turning_points])
    errs = []
    for tp in result.turning_points:
        i = int(np.argmin(np.abs(tp_t - tp.t)))
        if abs(tp_t[i] - tp.t) < 0.1 and abs(tp_a[i]) >= result.config.mode1_threshold_deg:
            errs.append(math.degrees(tp.angle) - tp_a[i])
    thr = math.radians(result.config.mode1_threshold_deg)
    amps = [abs(a) for _, a in truth.turning_points]
    same = [k for k in range(len(amps) - 2) if min(amps[k], amps[k + 2]) >= thr]
    periods = [tp_t[k + 2] - tp_t[k] for k in same]
    deltas = [math.log(amps[k + 2] / amps[k]) / (tp_t[k + 2] - tp_t[k]) for k in same]
    out = ["against the simulator's truth:"]
    if errs:
        e = np.array(errs)
        out.append(f"  amplitude error (>= {result.config.mode1_threshold_deg:g} deg): "
                   f"RMS {np.sqrt(np.mean(e**2)):.3f} deg, max {np.abs(e).max():.3f} deg "
                   f"over {len(e)} amplitudes")
    d = result.to_dict()
    if periods and d["period_s"]["average"]:
        out.append(f"  period: {d['period_s']['average']:.5f} s identified, "
                   f"{np.mean(periods):.5f} s true mean over the same amplitudes")
    if deltas and d["delta_per_s"]["average"]:
        out.append(f"  delta: {d['delta_per_s']['average']:.5f} 1/s identified, "
                   f"{np.mean(deltas):.5f} 1/s true mean over the same amplitudes")
    return "\n".join(out)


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
    p.add_argument("recording", metavar="REC", help="the recording file")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate; required when the file has no time column")
    p.add_argument("--columns", metavar="T,AT,AN",
                   help="column names to use (two names: no time column)")
    p.add_argument("--calibration", metavar="FILE",
                   help="TOML or JSON calibration of raw counts (per-axis offset, counts_per_g)")
    p.add_argument("--format", choices=("text", "counts"),
                   help="force the file format (default: detected)")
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

    p = sub.add_parser("demo", help="analyse the built-in example (the paper's pendulum)",
                       description="Simulate the paper's laboratory pendulum with a fixed "
                                   "seed and analyse it.")
    _add_analysis_options(p)
    _add_output_options(p)
    p.set_defaults(func=cmd_demo)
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
