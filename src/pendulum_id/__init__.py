"""pendulum-id: identify pendulum oscillation parameters from a dual-axis MEMS accelerometer.

The core needs numpy and scipy only::

    from pendulum_id import read_recording, analyze
    result = analyze(read_recording("rec.csv"), radius=0.42)
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import InputError, NoSwingError, ParameterError, PendulumIdError
from .pipeline import AnalysisConfig, Analyzer, analyze
from .readers import read_recording
from .recording import Recording
from .result import Result

__all__ = ["AnalysisConfig", "Analyzer", "InputError", "NoSwingError", "ParameterError",
           "PendulumIdError", "Recording", "Result", "analyze", "read_recording",
           "__version__"]
