"""Named simulator scenarios: the families the improved method is held to (issue 3).

``scenario(name, rate=..., seed=...)`` gives a :class:`SimulationConfig`; ``pendulum-id
simulate --scenario NAME`` uses the same table.
"""

from __future__ import annotations

import dataclasses

from pendulum_id.core.errors import ParameterError
from pendulum_id.sim.simulate import SimulationConfig, paper_demo_config

SCENARIOS: dict[str, dict] = {
    # a) the paper's laboratory pendulum (the demo)
    "paper": {},
    # b) a crane-sized pendulum: L_eq 2.4 m (T about 3.1 s), sensor a little beyond, 4 minutes
    "crane": dict(length_eq=2.4, radius=2.55, phi0_deg=-15.0, viscous=0.008, duration=240.0),
    # c) an imperfect sensor and link
    "imperfect": dict(noise=0.04, bias_t=0.03, bias_n=0.05, scale_t=0.01, scale_n=0.005,
                      misalignment_deg=1.5, jitter=0.0002, timestamp_error=0.0001,
                      loss=0.01, loss_burst=20.0),
    # d) dry friction that stops the swing within the recording
    "dry": dict(phi0_deg=-20.0, viscous=0.005, dry=0.05, duration=90.0),
    # e) harder: noisy, vibrating, spiky, lossy, misaligned, drifting, quantised; a 60 degree
    #    release with air drag and the sensor inside the centre of oscillation
    "hard": dict(noise=0.08, vibration=0.3, vibration_hz=30.0, spikes=0.0005, spike_size=15.0,
                 loss=0.02, misalignment_deg=2.0, bias_drift_t=0.03, bias_drift_n=0.03,
                 phi0_deg=60.0, viscous=0.004, quadratic=0.02, quantize=True, radius=0.30),
}


def scenario(name: str, rate: float | None = None, seed: int | None = None) -> SimulationConfig:
    """The simulator configuration of scenario ``name`` (see :data:`SCENARIOS`)."""
    if name not in SCENARIOS:
        raise ParameterError(f"scenario must be one of {', '.join(SCENARIOS)}, got {name!r}")
    cfg = dataclasses.replace(paper_demo_config(), **SCENARIOS[name])
    if rate is not None:
        cfg = dataclasses.replace(cfg, rate=rate)
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=seed)
    return cfg
