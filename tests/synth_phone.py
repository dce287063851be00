"""Synthetic phone / IMU recordings in phyphox format, made by the simulator (for the tests)."""

from __future__ import annotations

import math

import numpy as np

from pendulum_id.sim.simulate import SimulationConfig, simulate

RADIUS = 0.45
LENGTH = 0.5


def motion(phi0_deg=20.0, duration=30.0, hold=1.0, viscous=0.02, rate=100.0, seed=0):
    """The simulator's truth: t, phi, omega, epsilon (noise-free) and the config."""
    cfg = SimulationConfig(phi0_deg=phi0_deg, length_eq=LENGTH, radius=RADIUS, viscous=viscous,
                           hold=hold, duration=duration, rate=rate, seed=seed)
    _, truth = simulate(cfg)
    return truth


def rotation(deg_x=25.0, deg_y=-35.0, deg_z=50.0) -> np.ndarray:
    """A tilted mount: sensor frame = R @ (t, n, normal)."""
    def rx(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    def ry(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rz(a):
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return rz(math.radians(deg_z)) @ ry(math.radians(deg_y)) @ rx(math.radians(deg_x))


def write_phyphox(path, t, xyz, kind="linear_acceleration", unit=None) -> None:
    """A phyphox CSV export: quoted header, scientific notation."""
    if kind == "linear_acceleration":
        name, unit = "Linear Acceleration", unit or "m/s^2"
        absname = "Absolute acceleration"
    elif kind == "specific_force":
        name, unit = "Acceleration", unit or "m/s^2"
        absname = "Absolute acceleration"
    else:
        name, unit = "Gyroscope", unit or "rad/s"
        absname = "Absolute"
    head = ['"Time (s)"'] + [f'"{name} {c} ({unit})"' for c in "xyz"] + [f'"{absname} ({unit})"']
    data = np.column_stack([t, xyz, np.linalg.norm(xyz, axis=1)])
    with open(path, "w") as fh:
        fh.write(",".join(head) + "\n")
        for row in data:
            fh.write(",".join(f"{v:.9E}" for v in row) + "\n")


def gravity_free(truth, noise=0.01, seed=1) -> np.ndarray:
    """(a_t, a_n, 0) = (r phi'', r phi'^2, 0) plus noise, n x 3."""
    rng = np.random.default_rng(seed)
    held = truth.t < truth.release_t                  # held still: no acceleration
    a = np.column_stack([np.where(held, 0.0, RADIUS * truth.epsilon),
                         np.where(held, 0.0, RADIUS * truth.omega ** 2), np.zeros(len(truth.t))])
    return a + noise * rng.standard_normal(a.shape)


def gyro(truth, noise=0.005, seed=2) -> np.ndarray:
    """Rotation about the sensor's z axis: (0, 0, phi') plus noise, n x 3."""
    rng = np.random.default_rng(seed)
    w = np.column_stack([np.zeros(len(truth.t)), np.zeros(len(truth.t)), truth.omega])
    return w + noise * rng.standard_normal(w.shape)


def true_amplitudes(truth) -> np.ndarray:
    """|phi| at the true turning points (deg)."""
    return np.degrees(np.abs(truth.turning_points[:, 1]))


def true_period(truth, t0, t1) -> float:
    """Mean same-side period of the true turning points within [t0, t1]."""
    tp = truth.turning_points[:, 0]
    tp = tp[(tp >= t0) & (tp <= t1)]
    return float((tp[-1] - tp[0]) / ((len(tp) - 1) / 2))
