#!/usr/bin/env python3
"""Make the images in docs/ that the README shows: two figures of the demo and a screenshot of
the live view. Run with the project's venv (needs the [web] and [test] extras and Chromium)::

    .venv/bin/python scripts/make_docs_images.py            # writes docs/*.png
    .venv/bin/python scripts/make_docs_images.py --out DIR  # elsewhere
    .venv/bin/python scripts/make_docs_images.py --method paper

- ``docs/fig7_angle.png``, ``docs/fig8_amplitudes.png``: the demo recording (the paper's
  pendulum, simulated with seed 2016), analysed with the default method (improved; ``--method``
  chooses), as ``pendulum-id demo --plots`` draws them; Fig. 7 with the truth.
- ``docs/live_view.png``: the page of ``pendulum-id replay`` on the same recording, replayed at
  speed 8 and taken once the swing is in mode 1 with the arm well out to one side (with the
  improved method the page shows the provisional course while the recording plays).

The browser is Chromium at /usr/bin/chromium (Debian's), else Playwright's own.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from pendulum_id import AnalysisConfig, analyze
from pendulum_id.core.config import METHODS
from pendulum_id.io.plots import bytes_writer, render_figures
from pendulum_id.sim.simulate import paper_demo_config, simulate
from pendulum_id.io.sinks import StagedOutputs
from pendulum_id.web.app import create_app, running
from pendulum_id.web.hub import Hub
from pendulum_id.web.replay import Replay

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
FIGURES = ("fig7_angle", "fig8_amplitudes")


def launch(playwright):
    if Path(CHROMIUM).exists():
        return playwright.chromium.launch(executable_path=CHROMIUM, headless=True,
                                          args=CHROMIUM_ARGS)
    return playwright.chromium.launch(headless=True, args=CHROMIUM_ARGS)


def screenshot(rec, config, speed: float = 8.0, t_min: float = 30.0) -> bytes:
    """The live view's page once the replay is past ``t_min`` with the arm out (|phi| > 15)."""
    from playwright.sync_api import sync_playwright
    hub = Hub()
    with running(create_app(hub, Replay(rec, config, hub, speed=speed))) as url, \
            sync_playwright() as pw:
        browser = launch(pw)
        try:
            page = browser.new_page(viewport={"width": 1120, "height": 850})
            page.goto(url)
            deadline = time.monotonic() + 60
            ready = ("pendulumView.last && pendulumView.last.t >= %g && pendulumView.last.mode"
                     " === 1 && Math.abs(pendulumView.last.phi_deg) > 15" % t_min)
            while not page.evaluate(ready):
                if time.monotonic() > deadline:
                    raise SystemExit("the view never reached the state to show")
                time.sleep(0.01)
            return page.screenshot(full_page=True)
        finally:
            browser.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs", help="folder (default: docs/)")
    ap.add_argument("--method", choices=METHODS, default=AnalysisConfig.method,
                    help="analysis method (default: %(default)s, the CLI's default)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rec, truth = simulate(paper_demo_config())
    config = AnalysisConfig(sample_rate=rec.sample_rate, radius=paper_demo_config().radius,
                            method=args.method)
    result = analyze(rec, config=config)
    figures = render_figures(result, truth=truth, recording=rec)
    shot = screenshot(rec, config)
    with StagedOutputs() as out:                   # all three images, or none
        for name in FIGURES:
            out.add(args.out / f"{name}.png", bytes_writer(figures[name]))
        out.add(args.out / "live_view.png", bytes_writer(shot))
    for name in (*FIGURES, "live_view"):
        path = args.out / f"{name}.png"
        print(f"{path}: {path.stat().st_size // 1024} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
