"""``pendulum-id analyze | compare | demo | simulate``."""

from __future__ import annotations

import argparse
import dataclasses
import sys

from pendulum_id import api
from pendulum_id.cli.options import (
    add_analysis_options,
    add_output_options,
    add_reading_options,
    add_simulation_options,
    read_input,
    run_method,
    streamed_input,
)
from pendulum_id.cli.progress import command_bar
from pendulum_id.core.errors import ParameterError
from pendulum_id.core.progress import span
from pendulum_id.core.recording import Recording
from pendulum_id.io.readers import BlockReader
from pendulum_id.io.plots import stage_plots
from pendulum_id.io.sinks import StagedOutputs, angle_writer, format_tables, json_writer
from pendulum_id.methods import methods_for
from pendulum_id.methods.freeswing.analysis import format_summary
from pendulum_id.sim.evaluate import compare_with_truth, format_comparison
from pendulum_id.sim.simulate import (
    SimulationConfig,
    csv_writer,
    load_truth,
    paper_demo_config,
    simulate,
    truth_writer,
)


#: The share of an ``analyze`` run's work the analysis takes (the rest: writing the outputs).
ANALYSIS_SHARE = 0.9


def run_analysis(rec: Recording, args: argparse.Namespace, name: str,
                 blocks: BlockReader | None = None):
    """Analyse ``rec`` with the options of ``args`` (read from ``blocks`` where given, ``rec``
    its head) and write every output asked for (all of them, or none); print the tables
    unless ``--quiet``."""
    if "axes" in rec.meta and not args.quiet:
        ax = rec.meta["axes"]
        print(f"detected: format {rec.meta.get('format')}, kind {api.recording_kind(rec)} "
              f"({rec.meta.get('kind_source')}), tangential {ax['tangential_label']}, "
              f"radial {ax.get('radial_label', '-')} ({ax['source']})")
    with command_bar(args, f"{args.command} {name}") as bar:
        result = run_method(rec, args, name, progress=span(bar.follow, 0.0, ANALYSIS_SHARE),
                            blocks=blocks)
        data = None                           # the result as plain data, made once
        with StagedOutputs() as out:          # all the outputs, or none of them
            if args.json:
                data = result.to_dict()
                out.add(args.json, json_writer(data))
            if args.angle_out:
                bar.update(0.5 * (1.0 + ANALYSIS_SHARE))
                out.add(args.angle_out, angle_writer(result.course))
            if getattr(args, "plots", None):
                bar.update(0.5 * (1.0 + ANALYSIS_SHARE))
                stage_plots(out, result, args.plots, getattr(args, "truth", None), rec)
        bar.update(1.0)
    if not args.quiet:
        if result.method == "freeswing":
            print(format_summary(result))
        else:
            print(format_tables(result, data))
        for w in result.warnings:       # what the data contradict, also where a script looks
            print(f"pendulum-id: warning: {w}", file=sys.stderr)
    return result


def cmd_analyze(args: argparse.Namespace) -> int:
    """``pendulum-id analyze REC``: read, analyse, write the outputs asked for (a long plain
    file block by block, :func:`streamed_input`)."""
    blocks = streamed_input(args)
    if blocks is not None:
        run_analysis(blocks.head, args, args.recording, blocks=blocks)
    else:
        run_analysis(read_input(args), args, args.recording)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    """``pendulum-id compare REC``: every method for the data's kind, side by side."""
    if args.method is not None:
        raise ParameterError(f"--method {args.method}: compare runs every method for the kind "
                             "of data side by side; leave --method out")
    rec = read_input(args)
    truth = None
    if args.truth:
        truth = load_truth(args.truth)
    kind = api.recording_kind(rec)
    names = ("paper", "improved") if kind == "specific_force" else tuple(methods_for(kind))
    results = {m: run_method(rec, args, args.recording, method=m) for m in names}
    print(format_comparison(results, truth))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """``pendulum-id demo``: the paper's pendulum simulated (fixed seed) and analysed."""
    cfg = paper_demo_config()
    if not args.quiet:
        print(f"demo: the paper's laboratory pendulum, simulated (phi0 = {cfg.phi0_deg:g} deg, "
              f"L_eq = {cfg.length_eq:g} m, r = {cfg.radius:g} m, viscous damping "
              f"{cfg.viscous:g} 1/s, noise {cfg.noise:g} m/s^2, {cfg.rate:g} Hz, "
              f"{cfg.duration:g} s, seed {cfg.seed})\n")
    rec, truth = simulate(cfg)
    args.radius = cfg.radius
    args.truth = truth                        # drawn in the angle figure with --plots
    result = run_analysis(rec, args, "the demo recording")
    if not args.quiet:
        print("\n" + compare_with_truth(result, truth))
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """``pendulum-id simulate OUT.csv``: a simulated recording (and its truth)."""
    fields = {f.name: getattr(args, f.name) for f in dataclasses.fields(SimulationConfig)}
    # the shares of the work: the motion, the CSV file, the truth's JSON (the slowest)
    motion, written = (0.4, 0.55) if args.truth else (0.75, 1.0)
    with command_bar(args, f"simulate {args.output}") as bar:
        rec, truth = simulate(SimulationConfig(**fields), progress=span(bar.follow, 0, motion))
        with StagedOutputs() as out:          # the recording and its truth, or neither
            bar.update(motion)
            out.add(args.output, csv_writer(rec, counts=args.counts))
            bar.update(written)
            if args.truth:
                out.add(args.truth, truth_writer(truth))
        bar.update(1.0)
    if not args.quiet:
        print(f"{args.output}: {len(rec)} samples, {rec.duration:.2f} s at "
              f"{rec.sample_rate:.3f} Hz, {len(truth.turning_points)} turning points"
              + (f"; truth in {args.truth}" if args.truth else ""))
    return 0


def add_parsers(sub) -> None:
    """``analyze``, ``simulate``, ``compare`` and ``demo``."""
    p = sub.add_parser("analyze", help="analyse a recorded file",
                       description="Analyse a recording: CSV/whitespace text with a header "
                                   "(t, a_t, a_n in s and m/s^2), raw ADIS16006 counts, or a "
                                   "phone / IMU export (phyphox, MetaMotion); accelerations "
                                   "with gravity, without it, or a gyroscope's rate.")
    add_reading_options(p)
    p.add_argument("--truth", metavar="FILE",
                   help="the simulator's truth (from `simulate --truth`), drawn in --plots")
    add_analysis_options(p)
    add_output_options(p)
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("simulate", help="simulate a recording with known truth",
                       description="Simulate the nonlinear physical pendulum and its sensor.")
    p.add_argument("output", metavar="OUT.csv", help="the recording to write")
    p.add_argument("--truth", metavar="OUT.json", help="write the truth (turning points, "
                   "release, stop, the angle at every sample)")
    p.add_argument("--counts", action="store_true", help="write raw ADIS16006 counts")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_simulation_options(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("compare", help="the methods side by side (paper vs improved)",
                       description="Analyse a recording with every method for its kind of "
                                   "data and print them side by side; with --truth, against "
                                   "the simulator's truth too.")
    add_reading_options(p)
    p.add_argument("--truth", metavar="FILE", help="the simulator's truth (simulate --truth)")
    add_analysis_options(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("demo", help="analyse the built-in example (the paper's pendulum)",
                       description="Simulate the paper's laboratory pendulum with a fixed "
                                   "seed and analyse it.")
    add_analysis_options(p)
    add_output_options(p)
    p.set_defaults(func=cmd_demo)
