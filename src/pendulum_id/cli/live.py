"""``pendulum-id live | emulate``: a live link analysed as it comes, and the sensor emulated."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import signal
import sys
import threading
import time
from typing import IO

from pendulum_id.cli.options import (
    add_analysis_options,
    add_simulation_options,
    analysis_config,
    batch_arg,
    given_options,
    sigterm_as_ctrl_c,
)
from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import InputError, NoSwingError, ParameterError
from pendulum_id.core.recording import Recording
from pendulum_id.core.validation import parse_host_port
from pendulum_id.io.readers import load_calibration, read_recording
from pendulum_id.io.sinks import format_tables, write_json
from pendulum_id.live import protocol as P
from pendulum_id.live.emulate import (
    START_DELAY,
    Emulator,
    EmulatorOptions,
    parse_hostport,
)
from pendulum_id.live.link import Link
from pendulum_id.live.phyphox import AXES_SETTLE_S, PhyphoxLink
from pendulum_id.live.phyphox_server import PhyphoxEmulator
from pendulum_id.live.session import (
    AUTO_BATCH_MAX,
    AUTO_BATCH_PER_SOURCE,
    MAX_SOURCES,
    NOMINAL_RATE,
    STATUS_EVERY,
    LiveSession,
    format_value,
    run_session,
)
from pendulum_id.methods import make_method
from pendulum_id.methods.freeswing.analysis import format_summary
from pendulum_id.sim.simulate import SimulationConfig, simulate
from pendulum_id.web.live import LiveView


class _StatusLine:
    """The in-place status line on a terminal (nothing when stderr is not one)."""

    def __init__(self, session: LiveSession, stream: IO[str], enabled: bool) -> None:
        self.session, self.stream, self.enabled = session, stream, enabled
        self._last = 0.0
        self._shown = False

    def message(self, text: str) -> None:
        if self.enabled:
            self.stream.write("\r" + text[:self._width()] + "\x1b[K")
            self.stream.flush()
            self._shown = True

    def __call__(self) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last >= STATUS_EVERY:
            self._last = now
            self.message(self.session.status_line())

    def _width(self) -> int:
        try:
            cols = os.get_terminal_size(self.stream.fileno()).columns
        except (OSError, ValueError, AttributeError):
            cols = 0
        return cols - 1 if cols >= 40 else 159     # 0: a terminal that does not say

    def clear(self) -> None:
        if self.enabled and self._shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


# ----------------------------------------------------------------------------- command line

def add_parsers(sub) -> None:
    """``live`` and ``emulate``."""
    p = sub.add_parser(
        "live", help="analyse a live link (serial port, TCP, pty, a phone with phyphox)",
        description="Read the sensor module's frames from a link opened by URL (a serial "
                    "device such as /dev/ttyUSB0, socket://HOST:PORT, loop://), or a phone's "
                    "samples from phyphox's remote access (--phyphox), analyse them "
                    "with the same core as analyze, show a status line, append the angle "
                    "course as it goes and write the JSON at the end of the stream, at "
                    "--duration or on Ctrl-C.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--port", metavar="URL",
                     help="the link: a device, socket://HOST:PORT, loop://, ... (pyserial URL)")
    src.add_argument("--phyphox", metavar="http://PHONE:8080",
                     help="a phone running phyphox with 'Allow remote access' on: its "
                          "'Acceleration (without g)', 'Acceleration with g' or 'Gyroscope' "
                          "experiment is polled at the phone's pace (/get from the last time "
                          "received, so a reconnect loses nothing); the run ends when the "
                          "phone stops measuring")
    ph = p.add_argument_group("phyphox (with --phyphox)")
    ph.add_argument("--phyphox-buffers", metavar="T,X,Y,Z",
                    help="the time and x, y, z buffers to read (default: those of the first "
                         "of linear_acceleration, accelerometer, gyroscope in /config)")
    ph.add_argument("--phyphox-start", action="store_true",
                    help="start the phone's measurement (/control?cmd=start) if it is not "
                         "measuring")
    ph.add_argument("--axes", metavar="T[,N]",
                    help="the phone's tangential (or rotation) and radial axes, e.g. x or "
                         "-x,y (default: principal components of the first "
                         f"{AXES_SETTLE_S:g} s; a method that identifies from the whole run "
                         "at its end, free-swing or improved, takes them from all of it, as "
                         "analyze does)")
    p.add_argument("--baud", type=int, default=115200, metavar="N",
                   help="baud rate of a serial device (default: %(default)s)")
    p.add_argument("--format", choices=("api", "text"), default="api",
                   help="XBee API frames, or text lines 't a_t a_n' of a transparent link "
                        "(default: %(default)s)")
    p.add_argument("--escaped", action="store_true",
                   help="API mode 2: 0x7E, 0x7D, 0x11, 0x13 escaped")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="nominal sample rate (default: measured from the sensor timestamps)")
    p.add_argument("--calibration", metavar="FILE",
                   help="TOML or JSON calibration of the counts (as for analyze)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds (default: at the end of the stream)")
    p.add_argument("--reconnect-timeout", type=float, default=30.0, metavar="S",
                   help="keep reopening a dropped (or not yet available) link for S seconds "
                        "(default: %(default)s)")
    p.add_argument("--batch", type=batch_arg, default="auto", metavar="S|auto",
                   help="collect S seconds of samples per source before analysing them; 0: "
                        "analyse every read at once (lowest latency); auto (default): "
                        f"{AUTO_BATCH_PER_SOURCE * 1000:g} ms per sensor followed, at most "
                        f"{AUTO_BATCH_MAX:g} s, so one sensor is analysed frame by frame "
                        "and a thousand still keep up")
    p.add_argument("--max-sources", type=int, default=MAX_SOURCES, metavar="N",
                   help="follow at most N sensor addresses; the blocks of others are refused "
                        "and counted in the JSON (default: %(default)s)")
    p.add_argument("--flush-interval", type=float, default=0.0, metavar="S",
                   help="flush the files at most every S seconds, S <= 1 (default: after "
                        "every batch)")
    add_analysis_options(p)
    g = p.add_argument_group("output")
    g.add_argument("--json", metavar="OUT.json",
                   help="write the JSON summary (with link) when the run ends")
    g.add_argument("--angle-out", metavar="OUT.csv",
                   help="append the angle course t,phi_deg,omega_rad_s,epsilon_rad_s2,mode as "
                        "it is computed; with --method improved these are the running rows, "
                        "OUT.settled.csv beside it gets each row again once it is a period "
                        "old, from the identification then (the first three periods once "
                        "the first one lands), and the final course (the fit over the whole "
                        "run, as analyze gives it) is written at the end as OUT.final.csv")
    g.add_argument("--raw-out", metavar="REC.csv",
                   help="keep every accepted sample (t,x,y counts; with --phyphox a phyphox "
                        "export of the phone's axes) in a format analyze reads")
    g.add_argument("-q", "--quiet", action="store_true",
                   help="no status line and no tables at the end")
    g.add_argument("--web", metavar="HOST:PORT",
                   help="serve the live view in the browser at HOST:PORT (port 0: any free)")
    p.set_defaults(func=cmd_live)

    p = sub.add_parser(
        "emulate", help="emulate the sensor and central modules (TCP server or pty)",
        description="Play a recording (or --simulate) as the sensor module's XBee frames at "
                    "the recording's pace x --speed, over a TCP server (each client gets the "
                    "stream from the start) or a pseudo-terminal; or, with --phyphox-serve, "
                    "be a phone running phyphox that serves it over its remote access.")
    add_emulate_arguments(p)
    p.set_defaults(func=cmd_emulate)


def _check_live_args(args: argparse.Namespace) -> None:
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise ParameterError(f"--duration must be a positive number, got {args.duration!r}")
    if not (args.reconnect_timeout >= 0 and math.isfinite(args.reconnect_timeout)):
        raise ParameterError("--reconnect-timeout must be a number >= 0, got "
                             f"{args.reconnect_timeout!r}")
    if args.rate is not None and not (args.rate > 0 and math.isfinite(args.rate)):
        raise ParameterError(f"--rate must be a positive number, got {args.rate!r}")
    if args.baud <= 0:
        raise ParameterError(f"--baud must be a positive integer, got {args.baud!r}")
    if args.phyphox is None:
        for flag, value in (("--phyphox-buffers", args.phyphox_buffers),
                            ("--phyphox-start", args.phyphox_start or None),
                            ("--axes", args.axes)):
            if value is not None:
                raise ParameterError(f"{flag} needs --phyphox")
    else:
        for flag, value in (("--format text", args.format != "api" or None),
                            ("--escaped", args.escaped or None),
                            ("--calibration", args.calibration),
                            ("--baud", args.baud != 115200 or None),
                            ("--max-sources", args.max_sources != MAX_SOURCES or None)):
            if value is not None:
                raise ParameterError(f"{flag}: an option of the XBee link, not of --phyphox")


def cmd_live(args: argparse.Namespace) -> int:
    """``pendulum-id live``: 0 at the end of the stream, --duration or Ctrl-C; 1 when the
    link was lost for good or the analysis raised at the end (the outputs are written all
    the same); 2 on bad input or when no swing was found (after writing the outputs)."""

    _check_live_args(args)

    given = given_options(args)

    def make_config(rate: float) -> AnalysisConfig:
        return analysis_config(args, rate)

    if args.phyphox is not None:
        return _live_phyphox(args, make_config, given)
    # bad analysis options (and the improved method without a radius) fail here
    make_method(make_config(args.rate or NOMINAL_RATE), "specific_force", given=given)
    cal = load_calibration(args.calibration) if args.calibration else None
    view = None
    if getattr(args, "web", None):                  # the browser view (pendulum_id.web.live)
        view = LiveView(args.web, label=args.port)  # a bad address fails before any file
    session = LiveSession(make_config, protocol=args.format, escaped=args.escaped,
                          rate=args.rate, calibration=cal, angle_out=args.angle_out,
                          raw_out=args.raw_out, batch=args.batch,
                          flush_interval=args.flush_interval, max_sources=args.max_sources)
    if view is not None:
        view.attach(session)
    status = _StatusLine(session, sys.stderr, enabled=not args.quiet and sys.stderr.isatty())
    stop = threading.Event()
    link = Link(args.port, baudrate=args.baud, reconnect_timeout=args.reconnect_timeout,
                on_wait=status.message, cancel=stop)
    return _run_live(args, session, link, status, stop, view)


def _live_phyphox(args: argparse.Namespace, make_config, given: dict) -> int:
    """``live --phyphox URL``: the phone's /config is read first (it says what the data
    are, and so which method analyses them), then the files are opened and the run goes as
    over the XBee link."""
    view = LiveView(args.web, label=args.phyphox) if getattr(args, "web", None) else None
    stop = threading.Event()
    enabled = not args.quiet and sys.stderr.isatty()
    waiting = _StatusLine(None, sys.stderr, enabled=enabled)
    link = PhyphoxLink(args.phyphox, buffers=args.phyphox_buffers,
                       reconnect_timeout=args.reconnect_timeout, start=args.phyphox_start,
                       on_wait=waiting.message, cancel=stop)
    try:
        try:
            with sigterm_as_ctrl_c():       # SIGTERM while waiting for the phone is Ctrl-C
                link.open()                 # Ctrl-C here: KeyboardInterrupt, nothing kept
        finally:
            waiting.clear()
        kind = link.choice.kind
        config = make_config(args.rate or NOMINAL_RATE)
        if kind == "specific_force" and config.method == "improved" and config.radius is None:
            raise ParameterError(f"{args.phyphox}: the phone's accelerometer includes g: the "
                                 "improved method needs --radius M (or use --method paper)")
        make_method(config, kind, given=given)
        session = LiveSession(make_config, protocol="phyphox", rate=args.rate,
                              angle_out=args.angle_out, raw_out=args.raw_out, batch=args.batch,
                              flush_interval=args.flush_interval, decoder=link.decoder,
                              axes=args.axes)
    except BaseException:
        if view is not None:
            view.close()
        raise
    if view is not None:
        view.attach(session)
    status = _StatusLine(session, sys.stderr, enabled=enabled)
    link.on_wait = status.message
    return _run_live(args, session, link, status, stop, view)


def _run_live(args: argparse.Namespace, session: LiveSession, link, status: _StatusLine,
              stop: threading.Event, view) -> int:
    """Open the link (unless open), run the session, write the outputs: the part of
    ``live`` the XBee link and the phone share."""
    label = args.port or args.phyphox
    # SIGTERM while the link is being opened is Ctrl-C: nothing arrived, nothing is kept
    try:
        with sigterm_as_ctrl_c():
            if not link.is_open:
                link.open()                 # Ctrl-C here: KeyboardInterrupt, nothing kept
    except BaseException:
        status.clear()
        session.discard()                   # nothing arrived: leave no files behind
        if view is not None:
            view.close()
        raise
    # From here Ctrl-C (and SIGTERM) ask the loop to stop after the current read, so the
    # analysis is never cut in the middle of a block; a second Ctrl-C forces.
    restore = {}
    if threading.current_thread() is threading.main_thread():
        def on_signal(signum, frame):
            if stop.is_set():
                raise KeyboardInterrupt
            stop.set()
        for sig in (signal.SIGINT, signal.SIGTERM):
            restore[sig] = signal.signal(sig, on_signal)
    try:
        try:
            reason = run_session(session, link, duration=args.duration, stop=stop,
                                 on_tick=status)
            if isinstance(link, PhyphoxLink):
                link.fetch_pauses()         # run boundaries, as a phyphox export has them
        finally:
            link.close()
            status.clear()
        if reason == "stopped":
            reason = "interrupted"
        doc = session.finish(reason)
    finally:
        for sig, handler in restore.items():
            signal.signal(sig, handler)
        session.close()
        if view is not None:
            view.close(session)
    if isinstance(link, PhyphoxLink):
        doc["link"].update(link.stats())
    if args.json:
        write_json(doc, args.json)
    result = session.result
    if not args.quiet:
        if result is not None:
            print(format_summary(result) if result.method == "freeswing"
                  else format_tables(result))
            print()
        lk = doc["link"]
        if isinstance(link, PhyphoxLink):
            print(f"link: {lk['polls']} polls, {lk['answers']} answers, {lk['bytes']} bytes, "
                  f"{lk['samples']} samples, {lk['nan_points']} NaN points, "
                  f"{lk['bad_answers']} bad answers, {lk['gaps']} gaps, "
                  f"{lk['reconnects']} reconnects; ended: {reason}")
        else:
            print(f"link: {lk['frames']} frames, {lk['samples']} samples, {lk['bad_checksum']} "
                  f"bad checksums, {lk['lost_frames']} lost frames, {lk['resyncs']} resyncs, "
                  f"{lk['reconnects']} reconnects; ended: {reason}")
        for s in doc["sources"][1:]:
            r = s.get("result")
            print(f"source {s['address']}: {s['rows']} rows, "
                  + (f"{len(r['amplitudes'])} amplitudes, T {format_value(r['period_s']['average'], '.5f')} s"
                     if r else s.get("error", "no result")))
    bad = doc["link"].get("bad_answers", 0)
    if bad:
        first = (doc["link"].get("bad_answer_messages") or ["?"])[0]
        print(f"pendulum-id: warning: {bad} answer(s) could not be used; first: {first}",
              file=sys.stderr)
    if session.callback_error:
        print(f"pendulum-id: warning: {session.callback_errors} update callback error(s); "
              f"first:\n{session.callback_error}", file=sys.stderr)
    failed = [tr for tr in session.tracks.values() if tr.failure]
    for tr in failed:
        print(f"pendulum-id: error: source {tr.source}: {tr.error} (outputs written; "
              f"traceback follows)\n{tr.failure}", file=sys.stderr, end="")
    if failed:
        return 1
    if reason == "link lost":
        print(f"pendulum-id: {session.lost_message}", file=sys.stderr)
        return 1
    if session.error is not None:
        raise NoSwingError(f"no swing found in the live stream from {label}: "
                           f"{session.error}")
    return 0


def add_emulate_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``pendulum-id emulate`` (the simulator's options included)."""
    p.add_argument("recording", nargs="?", metavar="REC",
                   help="the recording to play (text or counts, with a time column)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--serve", metavar="HOST:PORT",
                       help="TCP server; port 0 picks a free port (printed)")
    where.add_argument("--pty", action="store_true",
                       help="a pseudo-terminal; its device path is printed")
    where.add_argument("--phyphox-serve", metavar="HOST:PORT",
                       help="be a phone running phyphox: serve REC over phyphox's remote "
                            "access (/config, /get, /control, /time) at the recording's pace x "
                            "--speed, measuring from the start until its last sample; for "
                            "live --phyphox http://HOST:PORT")
    p.add_argument("--simulate", action="store_true",
                   help="play a simulated recording (the simulation options below) instead "
                        "of REC")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="pace x real time; 0 = as fast as the link takes it (default: "
                        "%(default)s)")
    p.add_argument("--drop", type=float, default=0.0, metavar="P",
                   help="lose each frame with probability P")
    p.add_argument("--corrupt", type=float, default=0.0, metavar="P",
                   help="flip a bit in each frame with probability P")
    p.add_argument("--loop", action="store_true",
                   help="play again and again, no end-of-stream frame")
    p.add_argument("--frame-samples", type=int, default=20, metavar="N",
                   help=f"samples per frame, 1..{P.MAX_SAMPLES} (default: %(default)s)")
    p.add_argument("--address", default="0001", metavar="HEX",
                   help="source address: 4 hex digits (16-bit, frame 0x81) or 16 (64-bit, "
                        "0x80) (default: %(default)s)")
    p.add_argument("--sensors", type=int, default=1, metavar="N",
                   help="sensors on the link, addresses ADDRESS, ADDRESS+1, ... "
                        "(default: %(default)s)")
    p.add_argument("--format", choices=("api", "text"), default="api",
                   help="XBee API frames or text lines 't a_t a_n' (default: %(default)s)")
    p.add_argument("--escaped", action="store_true", help="API mode 2 (escaped bytes)")
    p.add_argument("--clock-offset", type=int, default=0, metavar="US",
                   help="added to the sensor timestamps (us), e.g. to test the 32-bit wrap")
    p.add_argument("--start-delay", type=float, default=START_DELAY, metavar="S",
                   help="wait S seconds after a client connects before playing (pyserial "
                        "discards what arrives while it opens the port) (default: "
                        "%(default)s)")
    p.add_argument("--clients", type=int, metavar="N",
                   help="exit after N clients (pty: readers) have been served "
                        "(default: serve until Ctrl-C)")
    p.add_argument("--json", metavar="OUT.json",
                   help="write what was sent, dropped and corrupted, per client, at exit")
    p.add_argument("-q", "--quiet", action="store_true",
                   help="print only the address or device path")
    add_simulation_options(p)          # includes --seed, also the seed of --drop/--corrupt


def _load(args: argparse.Namespace) -> tuple[Recording, str]:
    if args.simulate:
        if args.recording:
            raise ParameterError("give either REC or --simulate, not both")
        fields = {f.name: getattr(args, f.name) for f in dataclasses.fields(SimulationConfig)}
        rec, _ = simulate(SimulationConfig(**fields))
        return rec, "simulated recording"
    if not args.recording:
        raise ParameterError("give a recording REC or --simulate")
    try:
        rec = read_recording(args.recording)
    except InputError as exc:
        if "no time column" in str(exc):
            raise InputError(f"{args.recording} has no time column: emulate plays the samples "
                             "at their times") from None
        raise
    return rec, args.recording


def cmd_emulate(args: argparse.Namespace) -> int:
    """``pendulum-id emulate``: serve until the clients are done or Ctrl-C / SIGTERM, then
    print (and with --json write) what was sent, dropped and corrupted."""
    if args.clients is not None and args.clients < 1:
        raise ParameterError(f"--clients must be >= 1, got {args.clients!r}")
    if args.phyphox_serve:
        return _emulate_phyphox(args)
    opts = EmulatorOptions(speed=args.speed, drop=args.drop, corrupt=args.corrupt,
                           seed=args.seed, loop=args.loop, frame_samples=args.frame_samples,
                           address=args.address, sensors=args.sensors, escaped=args.escaped,
                           fmt=args.format, clock_offset_us=args.clock_offset)
    hostport = parse_hostport(args.serve) if args.serve else None
    rec, name = _load(args)
    out = open(os.devnull, "w") if args.quiet else sys.stdout
    if not (args.start_delay >= 0 and math.isfinite(args.start_delay)):
        raise ParameterError(f"--start-delay must be a number >= 0, got {args.start_delay!r}")
    emu = Emulator(rec, opts, out=out, clients=args.clients, start_delay=args.start_delay)
    if not args.quiet:
        n_frames = -(-len(rec) // opts.frame_samples)
        emu.say(f"playing {name}: {len(rec)} samples, {rec.duration:.2f} s, {n_frames} frames "
                f"of {opts.frame_samples} samples x {opts.sensors} sensor(s), speed {opts.speed:g}")
    try:
        with sigterm_as_ctrl_c():
            if hostport is not None:
                if args.quiet:
                    emu.serve_tcp(*hostport, ready=lambda: print(
                        f"{emu.address[0]}:{emu.address[1]}", flush=True))
                else:
                    emu.serve_tcp(*hostport)
            else:
                if args.quiet:
                    emu.serve_pty(ready=lambda: print(emu.pty_path, flush=True))
                else:
                    emu.serve_pty()
    except KeyboardInterrupt:
        emu.stop.set()
    # give client threads a moment to report
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline and threading.active_count() > 1 and any(
            th.daemon and th.is_alive() for th in threading.enumerate()):
        time.sleep(0.02)
    tot = emu.total()
    if not args.quiet:
        print(f"emulate: total: {tot['clients']} client(s), {tot['frames']} frames, "
              f"{tot['dropped']} dropped, {tot['corrupted']} corrupted", flush=True)
    if args.json:
        write_json({"clients": [s.to_dict() for s in emu.results], "total": tot,
                    "options": dataclasses.asdict(opts)}, args.json)
    if out is not sys.stdout:
        out.close()
    return 0


#: emulate's options of the XBee emulator, with their defaults (refused with --phyphox-serve)
_XBEE_ONLY = {"drop": ("--drop", 0.0), "corrupt": ("--corrupt", 0.0), "loop": ("--loop", False),
              "frame_samples": ("--frame-samples", 20), "address": ("--address", "0001"),
              "sensors": ("--sensors", 1), "format": ("--format", "api"),
              "escaped": ("--escaped", False), "clock_offset": ("--clock-offset", 0),
              "start_delay": ("--start-delay", START_DELAY), "clients": ("--clients", None)}


def _emulate_phyphox(args: argparse.Namespace) -> int:
    """``emulate --phyphox-serve HOST:PORT REC``: serve until Ctrl-C / SIGTERM."""
    for dest, (flag, default) in _XBEE_ONLY.items():
        if getattr(args, dest) != default:
            raise ParameterError(f"{flag}: an option of the XBee emulator, not of "
                                 "--phyphox-serve")
    host, port = parse_host_port(args.phyphox_serve, "--phyphox-serve", port_alone=False)
    rec, name = _load(args)
    emu = PhyphoxEmulator(rec, host, port, speed=args.speed)
    try:
        with sigterm_as_ctrl_c():
            address = emu.start()
            if args.quiet:
                print(f"{address[0]}:{address[1]}", flush=True)
            else:
                print(f"emulate: phyphox '{emu.title}' at http://{address[0]}:{address[1]} "
                      f"playing {name}: {len(rec)} samples, {rec.duration:.2f} s, speed "
                      f"{args.speed:g}", flush=True)
            while True:
                time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    summary = {"requests": emu.requests, "points_sent": emu.points_sent,
               "samples": len(rec), "session": emu.session}
    if not args.quiet:
        print(f"emulate: {sum(emu.requests.values())} requests, {emu.points_sent} points sent "
              f"of {len(rec)}", flush=True)
    if args.json:
        write_json(summary, args.json)
    return 0
