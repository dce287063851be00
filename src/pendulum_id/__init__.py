"""pendulum-id: identify pendulum oscillation parameters from a dual-axis MEMS accelerometer.

The core needs numpy and scipy only::

    import pendulum_id
    result = pendulum_id.analyze("rec.csv", radius=0.42)
    result.plot("angle")                    # matplotlib ([plots] extra)
    result.to_dataframe("amplitudes")       # pandas ([all] extra)

Layout: :mod:`pendulum_id.core` (recording, result, config, errors, physics),
:mod:`pendulum_id.methods` (the paper's method, the equation-of-motion fit, the free-swing
analysis, behind one interface), :mod:`pendulum_id.io` (readers, sinks, plots, report),
:mod:`pendulum_id.sim`, :mod:`pendulum_id.live`, :mod:`pendulum_id.web`,
:mod:`pendulum_id.cli`.
"""

from __future__ import annotations

from pendulum_id.api import analyze, load, method_for
from pendulum_id.core import __version__
from pendulum_id.core.config import AnalysisConfig
from pendulum_id.core.errors import (
           InputError,
           NoSwingError,
           ParameterError,
           PendulumIdError,
)
from pendulum_id.core.recording import Recording
from pendulum_id.core.result import Result
from pendulum_id.io.readers import read_recording
from pendulum_id.methods import EomFitMethod, FreeSwingMethod, Method, PaperMethod

__all__ = ["AnalysisConfig", "EomFitMethod", "FreeSwingMethod", "InputError", "Method",
           "NoSwingError", "PaperMethod", "ParameterError", "PendulumIdError", "Recording",
           "Result", "analyze", "load", "method_for", "read_recording", "__version__"]
