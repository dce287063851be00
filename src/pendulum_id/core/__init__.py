"""The core: the recording, the result, the configuration, the errors, validation and the
physics (each equation of the paper once). Imports numpy and scipy only."""

__version__ = "0.1.0"
