"""Result objects with named fields: what an analysis found, ready for the sinks."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pendulum_id.core import physics
from pendulum_id.core.errors import PendulumIdError
from pendulum_id.core.records import (
    BottomPassage,
    CleaningReport,
    Parameters,
    Period,
    Prediction,
    Release,
    Stop,
    Table1,
    TurningPoint,
)
from pendulum_id.core.serialize import json_text, jsonable
from pendulum_id.core.validation import check_option


class Course:
    """The angle course, one row per processed sample: t, phi, omega, epsilon (rad), mode.

    Rows are held (appended block by block), or computed on demand from a function of the
    row range (:meth:`computed`): a long recording's course then costs no memory until it is
    read, and :meth:`blocks` reads it a block at a time (the writers do). A live run lets
    the rows it wrote go (:meth:`release`), so a course followed for hours holds minutes.
    """

    def __init__(self) -> None:
        self._parts: list[np.ndarray] = []
        self._cache: np.ndarray | None = np.empty((0, 5))
        self._source: tuple[int, Callable[[int, int], np.ndarray]] | None = None
        self._released = 0              # the first rows, let go (release): counted only

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> "Course":
        """A course holding ``rows`` (n, 5): t, phi, omega, epsilon, mode."""
        c = cls()
        c._cache = rows
        return c

    @classmethod
    def computed(cls, n: int, rows_of: Callable[[int, int], np.ndarray]) -> "Course":
        """A course of ``n`` rows that ``rows_of(i, j)`` gives as an (j - i, 5) array, called
        for each block read (the same rows whatever the blocks)."""
        c = cls()
        c._cache = None
        c._source = (int(n), rows_of)
        return c

    @classmethod
    def joined(cls, courses: list["Course"]) -> "Course":
        """The rows of ``courses`` one after the other, computed block by block as read
        (each course's own rows; a course of runs analysed apart)."""
        edges = np.concatenate(([0], np.cumsum([len(c) for c in courses]))).astype(int)

        def rows_of(i: int, j: int) -> np.ndarray:
            parts = [c._range(max(i, lo) - lo, min(j, hi) - lo)
                     for c, lo, hi in zip(courses, edges[:-1], edges[1:]) if max(i, lo) < min(j, hi)]
            return np.vstack(parts) if parts else np.empty((0, 5))
        return cls.computed(int(edges[-1]), rows_of)

    def _range(self, i: int, j: int) -> np.ndarray:
        """Rows ``i:j`` (a computed course computes those only)."""
        if self._source is not None:
            return self._source[1](i, j)
        return self.rows[i:j]

    def extend(self, other: "Course") -> None:
        """Append the rows of ``other``."""
        if self._source is not None:
            self._cache, self._source = self._held(), None
        if self._cache is not None and len(self._cache):
            self._parts.append(self._cache)
        self._cache = None
        self._parts.append(other.rows)

    @property
    def rows(self) -> np.ndarray:
        """All rows as one (n, 5) array: t, phi, omega, epsilon (rad), mode (a computed
        course is computed whole, and kept). Refused once rows were released."""
        if self._released:
            raise RuntimeError(f"the first {self._released} rows of this course were "
                               "released: read the rest with since()")
        return self._held()

    def _held(self) -> np.ndarray:
        """The rows held (after those released) as one array."""
        if self._source is not None:
            n, _ = self._source
            rows = np.empty((n, 5))
            for i, block in zip(range(0, n, BLOCK_ROWS), self.blocks()):
                rows[i:i + len(block)] = block
            self._cache, self._source = rows, None
        if self._cache is None:
            self._cache = np.vstack(self._parts) if self._parts else np.empty((0, 5))
            self._parts = []
        return self._cache

    def blocks(self, size: int = 0) -> Iterator[np.ndarray]:
        """The rows in order, ``size`` at a time (default :data:`BLOCK_ROWS`): a computed
        course is computed block by block and not kept."""
        size = size or BLOCK_ROWS
        if self._source is None:
            rows = self.rows        # (refused once rows were released)
            for i in range(0, len(rows), size):
                yield rows[i:i + size]
            return
        n, rows_of = self._source
        for i in range(0, n, size):
            yield rows_of(i, min(i + size, n))

    def release(self, n: int) -> None:
        """Let the rows before row ``n`` go (a live run that wrote them): ``len`` still
        counts them and :meth:`since` gives the rows from ``n`` on; :attr:`rows` and
        :meth:`blocks` are refused from then on."""
        held = self._held()
        k = int(n) - self._released
        if not 0 <= k <= len(held):
            raise ValueError(f"cannot release the rows before row {n}: rows "
                             f"{self._released} to {self._released + len(held)} are held")
        self._cache = held[k:].copy() if k else held    # a copy: the old block is let go
        self._released = int(n)

    def since(self, n: int) -> np.ndarray:
        """The rows from row ``n`` on (``n`` no less than the rows released)."""
        if n < self._released:
            raise ValueError(f"row {n} of this course was released (rows before "
                             f"{self._released})")
        return self._held()[int(n) - self._released:]

    def tail(self, n: int) -> np.ndarray:
        """The last ``n`` rows (all of them if there are fewer); a computed course computes
        those only."""
        total = len(self)
        n = max(0, min(int(n), total))
        if self._source is not None:
            return self._source[1](total - n, total)
        return self.since(total - n)

    def __len__(self) -> int:
        if self._source is not None:
            return self._source[0]
        return self._released + len(self._held())

    t = property(lambda self: self.rows[:, 0])
    phi = property(lambda self: self.rows[:, 1])
    omega = property(lambda self: self.rows[:, 2])
    epsilon = property(lambda self: self.rows[:, 3])
    mode = property(lambda self: self.rows[:, 4].astype(int))


#: Rows of a course read at a time (:meth:`Course.blocks`).
BLOCK_ROWS = 100_000


def _deg(x: float | None) -> float | None:
    return None if x is None else math.degrees(x)


def _num(x: float | None) -> float | None:
    """JSON-safe number: NaN and inf become None."""
    if x is None or not math.isfinite(x):
        return None
    return float(x)


#: the tables :meth:`Result.to_dataframe` gives
TABLES = ("amplitudes", "periods", "predictions", "course")
#: what :meth:`Result.plot` draws
PLOTS = ("angle", "amplitudes", "accelerations", "prediction_error", "relative_error",
         "parameters")


@dataclass(repr=False)
class Result:
    """What an analysis found, with named fields.

    ``to_dict`` gives the JSON summary (docs/design.md, interfaces), ``to_json`` the same as
    text, ``to_dataframe`` one of its tables as a pandas DataFrame, ``plot`` a figure.
    """

    method: str
    config: Any
    source: str
    t_start: float | None
    t_end: float | None
    release: Release | None
    stop: Stop | None
    turning_points: list[TurningPoint]
    bottom_passages: list[BottomPassage]
    periods: list[Period]
    table2: dict
    table1: Table1 | None
    final_params: Parameters | None
    predictions: list[Prediction]
    course: Course
    cleaning: CleaningReport
    tangential_sign: int | None
    tangential_sign_source: str | None
    skipped_same_side: int = 0
    warnings: list[str] = field(default_factory=list)
    details: dict = field(default_factory=dict)       # what a method knows beyond the paper's
    extra_events: list[dict] = field(default_factory=list)

    def __repr__(self) -> str:
        d = self.table2 or {}

        def num(x, spec):
            return "-" if x is None or not math.isfinite(x) else format(x, spec)
        T = (d.get("period_s") or {}).get("average")
        delta = (d.get("delta_per_s") or {}).get("average")
        rel = f"{self.release.t:.3f} s" if self.release else "-"
        stop = f"{self.stop.t:.3f} s" if self.stop else "-"
        lines = [f"Result(method={self.method!r}, source={self.source!r})",
                 f"  T = {num(T, '.5f')} s, delta = {num(delta, '.6f')} 1/s, "
                 f"{len(self.turning_points)} amplitudes, {len(self.periods)} periods",
                 f"  release {rel}, stop {stop}, {len(self.course)} course rows"]
        if self.warnings:
            lines.append(f"  {len(self.warnings)} warning(s): {self.warnings[0]}")
        return "\n".join(lines)

    def to_json(self, indent: int | None = 1) -> str:
        """The JSON summary (:meth:`to_dict`) as text; NaN written as null. ``indent`` 1: as
        the outputs are written (:func:`~pendulum_id.core.serialize.json_text`); None: on
        one line; another number: :func:`json.dumps`'s indent."""
        if indent == 1:
            return json_text(self.to_dict())
        return json.dumps(jsonable(self.to_dict()), indent=indent, allow_nan=False)

    def to_dataframe(self, table: str = "amplitudes"):
        """One table of the result as a pandas DataFrame (needs pandas: the ``[all]`` extra).

        Parameters
        ----------
        table : {"amplitudes", "periods", "predictions", "course"}
            "amplitudes": ``t``, ``angle_deg`` (as in the JSON); "periods": ``t``, ``side``,
            ``period_s``, ``delta_per_s``; "predictions": ``t``, ``predicted_deg``,
            ``measured_deg``, ``error_deg``, ``mode``; "course": ``t``, ``phi_deg``,
            ``omega_rad_s``, ``epsilon_rad_s2``, ``mode`` (the angle file's columns).
        """
        check_option("table", table, TABLES)
        try:
            import pandas as pd
        except ImportError:
            raise PendulumIdError("to_dataframe needs pandas: pip install "
                                  "'pendulum-id[all]'") from None
        if table == "course":
            c = self.course
            return pd.DataFrame({"t": c.t, "phi_deg": np.degrees(c.phi), "omega_rad_s": c.omega,
                                 "epsilon_rad_s2": c.epsilon, "mode": c.mode})
        d = self.to_dict()
        columns = {"amplitudes": ["t", "angle_deg"],
                   "periods": ["t", "side", "period_s", "delta_per_s"],
                   "predictions": ["t", "predicted_deg", "measured_deg", "error_deg", "mode"]}
        return pd.DataFrame(d[table], columns=columns[table])

    def plot(self, which: str = "angle", ax=None, truth=None, recording=None):
        """Draw one figure of the result (needs matplotlib: the ``[plots]`` extra).

        Parameters
        ----------
        which : {"angle", "amplitudes", "accelerations", "prediction_error", "relative_error",
                 "parameters"}
            The paper's Fig. 7 (angle course), Fig. 8 (amplitude envelopes), Fig. 6
            (accelerations, needs ``recording``), Fig. 9 and 10 (prediction errors), or the
            identified parameters.
        ax : matplotlib Axes, optional
            Draw "angle" or "amplitudes" into it (a plain version) and return it; otherwise a
            new Figure is returned.
        truth, recording : optional
            The simulator's truth (drawn in the angle figure), the analysed recording.

        Returns
        -------
        matplotlib Figure, or ``ax``
        """
        check_option("which", which, PLOTS)
        from pendulum_id.io import plots  # matplotlib, an optional dependency
        return plots.plot(self, which, ax=ax, truth=truth, recording=recording)

    def _period_delta(self) -> tuple[float | None, float | None, float | None, float | None,
                                      float | None, float | None]:
        """(T, se T, delta, se delta, T0, se T0) as this result's method knows them."""
        t2, det = self.table2 or {}, self.details or {}
        T = (t2.get("period_s") or {}).get("average")
        delta = (t2.get("delta_per_s") or {}).get("average")
        se = t2.get("se") or {}
        T_se = (se.get("period_s") or {}).get("average")
        d_se = (se.get("delta_per_s") or {}).get("average")
        T0 = T0_se = None
        if "period_model" in det:                         # the improved method
            T0, T0_se = det["period_model"]["T0_s"], det["period_model"]["T0_se_s"]
        elif "period0_s" in det:                          # the free-swing analysis
            dm = det.get("damping") or {}
            delta, d_se = dm.get("delta_per_s", delta), dm.get("delta_se_per_s")
            T, T_se = det.get("period_mean_s", T), det.get("period_se_s")
            T0 = det.get("period0_s")
            T0_se = None if T0 is None or T_se is None or not T else T_se * T0 / T
        else:                                             # the paper's method
            rows = np.array([(p.period, p.delta, p.amplitude1, p.amplitude2)
                             for p in self.periods], dtype=float).reshape(-1, 4)
            finite = np.isfinite(rows[:, 0])
            per, dl = rows[finite, 0], rows[np.isfinite(rows[:, 1]), 1]
            if len(per) > 1:
                T_se = float(per.std(ddof=1) / math.sqrt(len(per)))
            if len(dl) > 1:
                d_se = float(dl.std(ddof=1) / math.sqrt(len(dl)))
            # T0: each period less its amplitude's lengthening (docs/design.md §2)
            t0 = per / physics.period_amplitude_factor(
                0.5 * (np.abs(rows[finite, 2]) + np.abs(rows[finite, 3])))
            if len(t0) > 1:
                T0, T0_se = float(t0.mean()), float(t0.std(ddof=1) / math.sqrt(len(t0)))
        return T, T_se, delta, d_se, T0, T0_se

    def headline(self) -> dict:
        """The headline figures with their standard errors, as this result's method knows
        them: ``period_s``, ``T0_s`` (the small-amplitude period), ``delta_per_s``, each with
        its ``*_se``; None where the method has none (the JSON ``headline``)."""
        T, T_se, delta, d_se, T0, T0_se = self._period_delta()
        return {"period_s": _num(T), "period_se_s": _num(T_se), "T0_s": _num(T0),
                "T0_se_s": _num(T0_se), "delta_per_s": _num(delta),
                "delta_se_per_s": _num(d_se)}

    def figures(self) -> dict:
        """The damping figures (log decrement, damping ratio, Q, tau, each with its standard
        error; under dry friction the friction and the loss per half swing) and, with a
        ``length`` in the configuration, g (see :func:`pendulum_id.core.physics.damping_figures`
        and :func:`~pendulum_id.core.physics.gravity_from_length`)."""
        T, T_se, delta, d_se, T0, T0_se = self._period_delta()
        out: dict = {}
        if T and delta is not None and math.isfinite(delta) and delta != 0:
            out["damping_figures"] = {"delta_per_s": delta, "delta_se_per_s": d_se,
                                      **physics.damping_figures(delta, T, d_se, T_se)}
            law = ((self.details or {}).get("damping") or {})
            mu = law.get("dry_rad_s2")
            pm = (self.details or {}).get("period_model")
            if mu and pm:
                out["damping_figures"]["friction_rad_s2"] = mu
                out["damping_figures"]["loss_per_half_swing_deg"] = math.degrees(
                    2.0 * mu / pm["omega0_rad_s"] ** 2)
        length = getattr(self.config, "length", None)
        if length and T0:
            g, g_se = physics.gravity_from_length(length, T0, T0_se)
            out.update(length_m=length, g_m_s2=g, g_se_m_s2=g_se,
                       g_from="T0, the small-amplitude period: g = L (2 pi / T0)^2")
        return out

    @property
    def amplitudes_deg(self) -> np.ndarray:
        """Signed amplitudes (deg), one per turning point."""
        return np.degrees([tp.angle for tp in self.turning_points])

    def table1_dict(self) -> dict | None:
        """The paper's Table 1: the parameters from the switch to mode 2 (or the last ones)."""
        if self.table1 is not None:
            t, amp, p = self.table1.t, self.table1.last_amplitude, self.table1.params
        elif self.final_params is not None:
            last = self.turning_points[-1]
            t, amp, p = last.t, last.angle, self.final_params
        else:
            return None
        return {"t": t, "last_amplitude_deg": math.degrees(amp), "period_s": p.period,
                "omega1_rad_s": p.omega1, "delta_per_s": p.delta,
                "reached_mode2": self.table1 is not None}

    def segment_dict(self) -> dict:
        """:meth:`to_dict` as one of a recording's segments or runs holds it (JSON
        ``segments``): without ``settings``, ``source`` and ``cleaning``, the recording's."""
        d = self.to_dict()
        for key in ("settings", "source", "cleaning"):
            d.pop(key, None)
        return d

    def to_dict(self) -> dict:
        """JSON-friendly summary (docs/design.md, interfaces)."""
        rel, stop = self.release, self.stop
        cfg = self.config
        events = []
        if rel is not None:
            events.append({"t": rel.t, "kind": "release",
                           "angle_deg": math.degrees(rel.static_angle)})
        if stop is not None:
            events.append({"t": stop.t, "kind": "stop", "angle_deg": math.degrees(stop.angle)})
        events = sorted(events + self.extra_events, key=lambda e: e["t"])
        t2 = self.table2
        return {
            "source": self.source,
            "method": self.method,
            "sample_rate_hz": cfg.sample_rate,
            "radius_m": cfg.radius,
            "t_start": self.t_start, "t_end": self.t_end,
            "release_t": rel.t if rel else None,
            "static_angle_deg": _deg(rel.static_angle) if rel else None,
            "stop_t": stop.t if stop else None,
            "stop_angle_deg": _deg(stop.angle) if stop else None,
            "tangential_sign": {"value": self.tangential_sign,
                                "source": self.tangential_sign_source},
            "amplitudes": [{"t": tp.t, "angle_deg": math.degrees(tp.angle)}
                           for tp in self.turning_points],
            "bottom_passages": [{"t": b.t, "omega_rad_s": b.omega} for b in self.bottom_passages],
            "period_s": t2["period_s"],
            "omega1_rad_s": t2["omega1_rad_s"],
            "delta_per_s": t2["delta_per_s"],
            "table2_count": t2["count"],
            "periods": [{"t": p.t, "side": p.side, "period_s": p.period,
                         "delta_per_s": _num(p.delta)} for p in self.periods],
            "predictions": [{"t": p.t, "predicted_deg": math.degrees(p.predicted),
                             "measured_deg": math.degrees(p.measured),
                             "error_deg": math.degrees(p.error), "mode": p.mode}
                            for p in self.predictions],
            "table1": self.table1_dict(),
            "events": events,
            "cleaning": self.cleaning.to_dict(),
            "skipped_same_side": self.skipped_same_side,
            "warnings": self.warnings,
            "settings": cfg.to_dict(),
            **self.details,
            "headline": self.headline(),
            **self.figures(),
        }
