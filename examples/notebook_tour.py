"""A tour of the Python API, as one would run it in a notebook.

    python examples/notebook_tour.py [OUT_DIR]

Simulates the paper's laboratory pendulum (a fixed seed), analyses it with both methods,
prints the results and their amplitude tables, and saves the angle figure into OUT_DIR
(default: the current folder). Needs the ``[all]`` extra (pandas, matplotlib).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pendulum_id
from pendulum_id.sim.simulate import paper_demo_config, simulate


def main(out_dir: Path) -> None:
    rec, truth = simulate(paper_demo_config())          # a Recording, and the truth
    improved = pendulum_id.analyze(rec, radius=0.42)    # the default: the improved method
    paper = pendulum_id.analyze(rec, radius=0.42, method="paper")
    print(improved)
    print(paper)

    amps = improved.to_dataframe("amplitudes")           # columns t, angle_deg
    print(amps.head().to_string(index=False))
    print(f"{len(amps)} amplitudes; the first {amps['angle_deg'].iloc[0]:+.3f} deg at "
          f"{amps['t'].iloc[0]:.3f} s (true: {math.degrees(truth.turning_points[0][1]):+.3f} "
          "deg)")
    periods = improved.to_dataframe("periods")
    print(f"mean period {periods['period_s'].mean():.5f} s over {len(periods)} periods")

    fig = improved.plot("angle", truth=truth)            # the paper's Fig. 7, matplotlib
    out = out_dir / "angle.png"
    fig.savefig(out, dpi=80)
    print(f"angle figure: {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("."))
