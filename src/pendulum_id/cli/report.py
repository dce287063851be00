"""``pendulum-id report | replay``: the HTML report and the browser's live view of a recording."""

from __future__ import annotations

import argparse
import math

from pendulum_id.cli.options import (
    add_analysis_options,
    add_reading_options,
    given_options,
    make_method,
    read_input,
    run_method,
    sigterm_as_ctrl_c,
)
from pendulum_id.cli.progress import command_bar
from pendulum_id.core.errors import ParameterError
from pendulum_id.core.progress import span
from pendulum_id.io.report import write_report
from pendulum_id.sim.simulate import load_truth
from pendulum_id.web.app import bind_socket, create_app, parse_address, serve, url_of
from pendulum_id.web.hub import Hub
from pendulum_id.web.replay import Replay


#: The share of a report's work the analysis takes (the rest: drawing the figures).
ANALYSIS_SHARE = 0.8


def cmd_report(args: argparse.Namespace) -> int:
    """``pendulum-id report REC``: analyse and write the HTML report atomically."""
    truth = None
    if args.truth:
        truth = load_truth(args.truth)          # a bad truth file fails before any work
    rec = read_input(args)
    with command_bar(args, f"report {args.recording}") as bar:
        share = 1.0 if args.no_figures else ANALYSIS_SHARE
        result = run_method(rec, args, args.recording, progress=span(bar.follow, 0.0, share))
        path = write_report(result, args.output, recording=rec, truth=truth,
                            figures=not args.no_figures)
        bar.update(1.0)
    if not args.quiet:
        print(f"{path}: report of {args.recording} written")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """``pendulum-id replay REC --radius M [--speed X] [--web HOST:PORT]``."""
    if not (math.isfinite(args.speed) and args.speed > 0):
        raise ParameterError(f"--speed must be a positive number, got {args.speed:g}")
    host, port = parse_address(args.web)
    rec = read_input(args)
    method = make_method(rec, args, args.recording)     # a bad option fails before serving
    hub = Hub()
    replay = Replay(rec, method.config, hub, speed=args.speed,
                    wait_for_client=not args.no_wait, source=args.recording,
                    given=given_options(args))
    app = create_app(hub, replay, hosts=(host,))
    sock = bind_socket(host, port)
    try:
        # SIGTERM stops the view as Ctrl-C does (the server raises it again once shut down):
        # the process ends through its exit handlers, so the worker of the provisional fits
        # is shut down with it
        with sigterm_as_ctrl_c():
            if args.quiet:
                print(url_of(sock), flush=True)
            else:
                when = "now" if args.no_wait else "when the page connects"
                print(f"pendulum-id: serving the live view of {args.recording} at "
                      f"{url_of(sock)} (speed {args.speed:g}, starts {when}; Ctrl-C to stop)",
                      flush=True)
            serve(app, sock)
    except KeyboardInterrupt:                   # Ctrl-C is how the view is stopped
        pass
    finally:
        sock.close()
    return 0


def add_parsers(sub) -> None:
    """``report`` and ``replay``."""
    p = sub.add_parser("report", help="write a self-contained HTML report of a recording",
                       description="Analyse a recording and write one HTML file with the "
                                   "figures, the parameter tables, the events, what cleaning "
                                   "found and the settings; nothing is loaded from the network.")
    add_reading_options(p)
    p.add_argument("-o", "--output", metavar="OUT.html", default="report.html",
                   help="the report to write (default: %(default)s)")
    p.add_argument("--truth", metavar="FILE",
                   help="the simulator's truth (from `simulate --truth`), drawn in Fig. 7")
    p.add_argument("--no-figures", action="store_true", help="tables only, no figures")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_analysis_options(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("replay", help="replay a recording in the browser's live view",
                       description="Feed a recording to the analysis block by block at its "
                                   "real pace (times --speed) and serve the live view: a page "
                                   "at / and a WebSocket at /ws.")
    add_reading_options(p)
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="replay speed, 1 = real time (default: %(default)s)")
    p.add_argument("--web", metavar="HOST:PORT", default="127.0.0.1:8000",
                   help="where to serve the view (default: %(default)s; port 0: any free one)")
    p.add_argument("--no-wait", action="store_true",
                   help="start at once instead of when the first page connects")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the address")
    add_analysis_options(p)
    p.set_defaults(func=cmd_replay)

