"""Every option helper the commands share: how to read a recording, the analysis settings,
the outputs, the simulation; and the one way a command builds its configuration and method.

The analysis options default to None: only what the user gave reaches the configuration,
so a setting the chosen method cannot honour is rejected (exit 2) instead of ignored.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import signal
import threading
from contextlib import contextmanager

from pendulum_id import api
from pendulum_id.core.config import (
    METHODS,
    PAPER_Q_N,
    PAPER_Q_T,
    PAPER_R,
    AnalysisConfig,
    KalmanConfig,
)
from pendulum_id.core.errors import NoSwingError, ParameterError
from pendulum_id.core.progress import Progress
from pendulum_id.core.recording import Recording
from pendulum_id.core.validation import check_nonnegative
from pendulum_id.io.readers import FORMATS, XYZ_FORMATS, BlockReader
from pendulum_id.methods import KINDS, Method
from pendulum_id.sim.simulate import SimulationConfig

EXIT_BAD_INPUT = 2

#: analysis option dest -> (AnalysisConfig field, flag)
_ANALYSIS = {
    "tangential_sign": ("tangential_sign", "--tangential-sign"),
    "mode1_threshold": ("mode1_threshold_deg", "--mode1-threshold"),
    "decimation": ("decimation", "--decimation"),
    "decimation_mode": ("decimation_mode", "--decimation-mode"),
    "length": ("length", "--length"),
}
_KALMAN = {"q_t": "--q-t", "q_n": "--q-n", "r": "--r"}


def add_reading_options(p: argparse.ArgumentParser, recording: bool = True) -> None:
    """REC (unless ``recording`` is False) and how to read it (analyze, compare, report,
    replay, batch)."""
    if recording:
        p.add_argument("recording", metavar="REC", help="the recording file")
    g = p.add_argument_group("reading")
    g.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate; required when the file has no time column")
    g.add_argument("--columns", metavar="T,AT,AN",
                   help="column names to use (two names: no time column)")
    g.add_argument("--calibration", metavar="FILE",
                   help="TOML or JSON calibration of raw counts (per-axis offset, counts_per_g)")
    g.add_argument("--format", choices=tuple(FORMATS) + XYZ_FORMATS,
                   help="force the file format (default: detected)")
    g.add_argument("--kind", choices=KINDS,
                   help="what the file holds (default: detected from the header)")
    g.add_argument("--gravity", choices=("included", "removed"),
                   help="accelerations with gravity included or removed (default: detected)")
    g.add_argument("--t-start", type=float, metavar="S",
                   help="analyse from this time on (s, the file's own times)")
    g.add_argument("--t-end", type=float, metavar="S", help="analyse up to this time (s)")
    g.add_argument("--axes", metavar="T[,N]",
                   help="axes of a three-axis file: tangential (or rotation) and radial, "
                        "e.g. x or -x,y (default: principal components)")


def add_analysis_options(p: argparse.ArgumentParser) -> None:
    """The analysis settings (every command that analyses)."""
    g = p.add_argument_group("analysis")
    g.add_argument("--radius", type=float, metavar="M",
                   help="distance of the sensor from the pivot (m); the improved method "
                        "estimates it from specific-force data (and warns when the one given "
                        "disagrees); the paper's method and gravity-free data need it for the "
                        "angular velocity at the bottom (eq. 2) and to derive the a_t polarity")
    g.add_argument("--method", choices=METHODS,
                   help="identification method: improved (default; the equation-of-motion fit "
                        "for accelerometers with gravity, the free-swing analysis for "
                        "gravity-free or gyroscope data), paper (the paper's method) or "
                        "freeswing")
    g.add_argument("--length", type=float, metavar="L",
                   help="a measured length (m), the pivot-to-centre distance of a simple "
                        "pendulum or L_eq: the result then holds g = L (2 pi / T0)^2")
    g.add_argument("--tangential-sign", type=int, choices=(1, -1), metavar="{1,-1}",
                   help="override the a_t polarity: the side of a turning point is the sign of "
                        "SIGN*a_t (default: derived from the period and the radius)")
    g.add_argument("--mode1-threshold", type=float, metavar="DEG",
                   help="amplitudes at least this large are predicted in mode 1 "
                        "(default: 10 deg)")
    g.add_argument("--decimation", type=int, metavar="N",
                   help="paper method: decimation factor after the Kalman filter (default: 10)")
    g.add_argument("--decimation-mode", choices=("mean", "pick"),
                   help="paper method: mean of each run of N samples, or every N-th sample as "
                        "the paper (default: mean)")
    g.add_argument("--q-t", type=float, metavar="Q",
                   help=f"paper method: Kalman process noise on a_t (default: {PAPER_Q_T})")
    g.add_argument("--q-n", type=float, metavar="Q",
                   help=f"paper method: Kalman process noise on a_n (default: {PAPER_Q_N})")
    g.add_argument("--r", type=float, metavar="R",
                   help=f"paper method: Kalman measurement noise, both axes (default: {PAPER_R})")


def add_output_options(p: argparse.ArgumentParser) -> None:
    """The output options: --json, --angle-out, --plots, -q."""
    g = p.add_argument_group("output")
    g.add_argument("--json", metavar="OUT.json", help="write the JSON summary")
    g.add_argument("--angle-out", metavar="OUT.csv",
                   help="write the angle course t,phi_deg,omega_rad_s,epsilon_rad_s2,mode")
    g.add_argument("--plots", metavar="DIR", help="write the figures (PNG) into DIR")
    g.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def field_help(cls: type) -> dict[str, str]:
    """Each field's description from a numpydoc ``Parameters`` section (``a, b : type`` lines
    share the text under them), for ``--help``."""
    out: dict[str, str] = {}
    names: list[str] = []
    for line in (cls.__doc__ or "").splitlines():
        head = re.match(r"^    (\w+(?:, \w+)*) : ", line)
        if head:
            names = head.group(1).split(", ")
        elif names and line.startswith("        "):
            for n in names:
                out[n] = (out.get(n, "") + " " + line.strip()).strip()
        elif not line.strip():
            names = []
    return out


def add_simulation_options(p: argparse.ArgumentParser) -> None:
    """One option per field of the simulator's configuration, with its meaning and unit."""
    g = p.add_argument_group("simulation (defaults: the paper's laboratory pendulum)")
    helps = field_help(SimulationConfig)
    for f in dataclasses.fields(SimulationConfig):
        flag = "--" + f.name.replace("_", "-")
        text = helps.get(f.name, "").replace("%", "%%")
        if f.type in (bool, "bool"):
            g.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                           help=f"{text} (default: %(default)s)")
        else:
            typ = int if f.type in (int, "int") else float
            g.add_argument(flag, type=typ, default=f.default, metavar="X",
                           help=f"{text} (default: {f.default})")


def given_options(args: argparse.Namespace) -> dict[str, str]:
    """The analysis settings the user gave: AnalysisConfig field -> the flag(s) given."""
    given = {field: flag for dest, (field, flag) in _ANALYSIS.items()
             if getattr(args, dest, None) is not None}
    kal = [flag for dest, flag in _KALMAN.items() if getattr(args, dest, None) is not None]
    if kal:
        given["kalman"] = "/".join(kal)
    return given


def analysis_config(args: argparse.Namespace, sample_rate: float) -> AnalysisConfig:
    """The configuration from the options the user gave (the rest at their defaults)."""
    kw = {field: getattr(args, dest) for dest, (field, _) in _ANALYSIS.items()
          if getattr(args, dest, None) is not None}
    if any(getattr(args, dest, None) is not None for dest in _KALMAN):
        d = KalmanConfig()
        r = args.r
        kw["kalman"] = KalmanConfig(q_t=d.q_t if args.q_t is None else args.q_t,
                                    q_n=d.q_n if args.q_n is None else args.q_n,
                                    r_t=d.r_t if r is None else r, r_n=d.r_n if r is None else r)
    return AnalysisConfig(sample_rate=sample_rate, radius=args.radius,
                          method=args.method or "improved", **kw)


def reading_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of :func:`pendulum_id.api.load` that the reading options give."""
    return {"rate": args.rate, "columns": args.columns, "calibration": args.calibration,
            "fmt": args.format, "kind": getattr(args, "kind", None),
            "gravity": getattr(args, "gravity", None), "axes": getattr(args, "axes", None),
            "t_start": getattr(args, "t_start", None), "t_end": getattr(args, "t_end", None)}


def read_input(args: argparse.Namespace) -> Recording:
    """``args.recording`` read and its kind settled (--format, --kind, --gravity, --axes)."""
    return api.load(args.recording, **reading_options(args))


def make_method(rec: Recording, args: argparse.Namespace, name: str,
                method: str | None = None) -> Method:
    """The method for ``rec`` (routed by its kind) with the options of ``args``."""
    config = analysis_config(args, rec.sample_rate)
    if method is not None:
        config = dataclasses.replace(config, method=method)
    return api.method_for(rec, config, given_options(args))


def streamed_input(args: argparse.Namespace) -> BlockReader | None:
    """``args.recording`` as a reader of its blocks (:func:`pendulum_id.api.open_stream`: a
    long plain file, read as :func:`read_input` reads it), or None to read it whole. Plots
    draw the samples, so with ``--plots`` it is read whole."""
    if getattr(args, "plots", None):
        return None
    return api.open_stream(args.recording, **reading_options(args))


def run_method(rec: Recording, args: argparse.Namespace, name: str, method: str | None = None,
               progress: Progress | None = None, blocks: BlockReader | None = None):
    """Analyse ``rec`` as the options say (read block by block from ``blocks`` where given;
    ``rec`` is then its head); a missing swing names the recording.
    ``progress(done, total)`` follows the analysis."""
    m = make_method(rec, args, name, method)
    try:
        if blocks is not None:
            return m.run_blocks(blocks.blocks, blocks.rows, progress=progress)
        return m.run(rec.t, rec.a_t, rec.a_n, progress=progress)
    except NoSwingError as exc:
        raise NoSwingError(f"no swing found in {name}: {exc}") from None


def batch_arg(text: str) -> float | str:
    """``--batch``: "auto" or a number of seconds >= 0."""
    if text == "auto":
        return text
    try:
        return check_nonnegative("--batch", text)
    except ParameterError:
        raise argparse.ArgumentTypeError(f"expected seconds >= 0 or 'auto', got {text!r}") \
            from None


@contextmanager
def sigterm_as_ctrl_c():
    """Within the block SIGTERM raises KeyboardInterrupt, as Ctrl-C does (so a command ends
    through its own cleanup and the interpreter's exit handlers); the handler before is put
    back after it. Outside the main thread, where no handler can be set, nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise KeyboardInterrupt
    before = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)
