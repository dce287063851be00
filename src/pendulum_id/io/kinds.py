"""Input kinds and their physics, and the phone / IMU formats that carry them.

Kinds (``Recording.meta["kind"]``):

``"specific_force"``
    An accelerometer with gravity included (the paper's sensor, docs/design.md §2):
    a_t = r phi'' + g sin(phi), a_n = r phi'^2 + g cos(phi).
``"linear_acceleration"``
    Gravity removed by the device (phyphox "Acceleration (without g)", IMU "linear
    acceleration"): a_t = r phi'', a_n = r phi'^2.
``"angular_rate"``
    A gyroscope about the pivot axis: phi' directly (rad/s; deg/s converted).

Three-axis files keep all axes in ``meta["xyz"]`` (n x 3, SI units); the tangential and
radial axes (or the rotation axis of a gyroscope) are found by principal components unless
``axes`` names them. A tilted mount mixes the swing (f) and the centripetal 2f on every axis;
the first principal component is the swing direction, the radial axis is the remaining
direction with the largest mean (r phi'^2 >= 0) and 2f content.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pendulum_id.core.errors import InputError
from pendulum_id.core.physics import STANDARD_GRAVITY
from pendulum_id.core.recording import Recording
from pendulum_id.io.timing import repair_time
from pendulum_id.io.units import acceleration_scale, rate_scale, time_scale

__all__ = ["KINDS", "sniff_format", "read_xyz", "principal_axes", "parse_axes", "apply_kind"]

KINDS = ("specific_force", "linear_acceleration", "angular_rate")
#: Readings beyond this (m/s^2, or rad/s) come from no sensor: a corrupted row.
MAX_READING = 1e5
_NUM = re.compile(r"^[\s\"']*[-+0-9.]")

# (format name, kind, header patterns of x/y/z, time pattern, unit pattern)
_PHYPHOX = [
    ("phyphox", "linear_acceleration", r"linear acceleration ([xyz])"),
    ("phyphox", "specific_force", r"acceleration ([xyz])"),
    ("phyphox", "angular_rate", r"gyroscope ([xyz])"),
]


def sniff_delimiter(header: str) -> str | None:
    """The first of ``,``, ``;``, tab found in a header line; None means whitespace."""
    return next((d for d in (",", ";", "\t") if d in header), None)


def _fields(line: str) -> list[str]:
    d = sniff_delimiter(line)
    parts = line.split(d) if d else line.split()
    return [p.strip().strip("\"'").strip() for p in parts]


def _unit_scale(name: str, kind: str, source: str) -> float:  # kind "accelerometer" too
    """SI per unit of a data column (:mod:`pendulum_id.io.units`)."""
    return (rate_scale(name, source) if kind == "angular_rate"
            else acceleration_scale(name, source))


def sniff_format(header: str, source: str = "header") -> dict | None:
    """The phone / IMU format of a header line, or None (cheap: the header only).

    Returns a dict ``format, kind, time (column index), time_scale, axes {x,y,z: index},
    scale`` (to SI).
    """
    names = _fields(header)
    low = [n.lower() for n in names]
    if any("time" == re.sub(r"\s*[(\[].*$", "", n) for n in low):      # phyphox
        t = next(i for i, n in enumerate(low) if re.sub(r"\s*[(\[].*$", "", n) == "time")
        for fmt, kind, pat in _PHYPHOX:
            ax = {}
            for i, n in enumerate(low):
                m = re.match(pat + r"\b", n)
                if m and (kind != "specific_force" or not n.startswith("linear")):
                    ax.setdefault(m.group(1), i)
            if len(ax) == 3:
                return {"format": fmt, "kind": kind, "time": t,
                        "time_scale": time_scale(names[t], source), "axes": ax,
                        "scale": _unit_scale(names[ax["x"]], kind, source)}
    if any(n.startswith("elapsed") for n in low) and any("x-axis" in n for n in low):  # mbient
        t = next(i for i, n in enumerate(low) if n.startswith("elapsed"))
        ax = {c: next((i for i, n in enumerate(low) if n.startswith(f"{c}-axis")), None)
              for c in "xyz"}
        if None in ax.values():
            return None             # not the three axes a MetaMotion export holds
        unit = names[ax["x"]].lower()
        kind = "angular_rate" if ("deg/s" in unit or "rad/s" in unit or "dps" in unit) \
            else "accelerometer"        # with gravity or without: the data tell (read_xyz)
        return {"format": "mbient", "kind": kind, "time": t,
                "time_scale": time_scale(names[t], source), "axes": ax,
                "scale": _unit_scale(names[ax["x"]], kind, source)}
    return None


def parse_pauses(text: str) -> list[float]:
    """phyphox run boundaries: the experiment times of the START/PAUSE events of a
    ``time.csv`` (any of phyphox's delimiters, decimal point or comma)."""
    out = []
    lines = text.splitlines()
    header = lines[0] if lines else ""
    d = sniff_delimiter(header)             # the header has no number: a comma is a delimiter
    for line in lines[1:]:
        f = [p.strip().strip("\"'") for p in (line.split(d) if d else line.split())]
        if len(f) >= 2 and f[0].upper() in ("START", "PAUSE"):
            value = f[1].replace(",", ".") if d in (";", "\t") else f[1]
            try:
                out.append(float(value))
            except ValueError:
                continue            # a broken event row: the boundaries are a hint only
    return sorted(set(v for v in out if v > 0))


def _pauses(path: Path) -> list[float]:
    """phyphox run boundaries from a ``time.csv`` beside the file or in ``meta/``."""
    for cand in (path.parent / "time.csv", path.parent / "meta" / "time.csv"):
        if cand.is_file() and cand != path:
            try:
                return parse_pauses(cand.read_text(encoding="utf-8-sig"))
            except (OSError, UnicodeDecodeError):
                return []
    return []


def read_xyz(text: str, name: str, info: dict, path: Path | None = None,
             pauses: list[float] | None = None) -> Recording:
    """Read a phyphox / mbient table; t, xyz (SI) into a Recording with meta kind, xyz.

    ``pauses``: the run boundaries when known (a zip export's ``meta/time.csv``), else read
    from a ``time.csv`` beside ``path``.
    """
    numbered = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1)
                if ln.strip() and not ln.lstrip().startswith("#")]
    header = numbered[0][1]
    d = sniff_delimiter(header)
    comma = d in (";", "\t")               # phyphox offers a decimal comma with these
    ncol = len(_fields(header))
    rows, linenos = [], []
    used = [info["time"], info["axes"]["x"], info["axes"]["y"], info["axes"]["z"]]
    for k, line in numbered[1:]:
        f = line.split(d) if d else line.split()
        if len(f) != ncol:
            raise InputError(f"{name}:{k}: {len(f)} fields, expected {ncol}")
        try:
            cells = [f[i].strip().strip("\"'") for i in used]
            rows.append([float(c.replace(",", ".") if comma else c) for c in cells])
        except ValueError:
            raise InputError(f"{name}:{k}: could not convert a field to a number") from None
        linenos.append(k)
    if len(rows) < 2:
        raise InputError(f"{name}: no data rows")
    v = np.asarray(rows, dtype=float)
    if not np.isfinite(v).all():
        bad = int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise InputError(f"{name}:{linenos[bad]}: not a finite number")
    wild = np.abs(v[:, 1:] * info["scale"]) > MAX_READING
    if wild.any():
        r, c = (int(x[0]) for x in np.nonzero(wild))
        raise InputError(f"{name}:{linenos[r]}: field {'xyz'[c]!r}: {v[r, c + 1]:g} is beyond "
                         f"any sensor's range ({MAX_READING:g} SI units)")
    t = v[:, 0] * info["time_scale"]
    if info["format"] == "mbient" and t[0] > 1e6:
        t = t - t[0]
    t, keep, timing = repair_time(t, name, np.asarray(linenos))
    xyz = v[keep, 1:] * info["scale"]
    step = np.diff(t)
    meta = {"source": name, "format": info["format"], "kind": info["kind"],
            "kind_source": "header", "xyz": xyz, "axis_names": ["x", "y", "z"],
            "columns": {"t": _fields(header)[info["time"]]},
            "pauses": (pauses if pauses is not None
                       else _pauses(path) if path is not None else []),
            "delimiter": d or " ", "calibration": None, "timing": timing}
    if info["kind"] == "accelerometer":     # a header that does not say whether g is in
        meta["kind"], meta["kind_source"] = gravity_from_data(xyz), "data"
    rec = Recording(t, xyz[:, 0], xyz[:, 1], 1.0 / float(np.median(step)), meta)
    return apply_kind(rec)


def gravity_from_data(xyz: np.ndarray, g: float = STANDARD_GRAVITY) -> str:
    """Specific force or linear acceleration, from the mean of three accelerometer axes.

    With gravity included the mean vector is about g long whatever the mount (the swing
    averages out); with gravity removed it is about 0. The midpoint g/2 tells them apart.
    """
    mean = np.linalg.norm(np.mean(xyz, axis=0))
    return "specific_force" if mean > 0.5 * g else "linear_acceleration"


def parse_axes(spec: str) -> list[tuple[int, float]]:
    """``"x"``, ``"-x,y"``: axis indices with signs (tangential / rate, then radial)."""
    out = []
    for tok in spec.split(","):
        tok = tok.strip().lower()
        sign = -1.0 if tok.startswith("-") else 1.0
        tok = tok.lstrip("+-")
        if tok not in ("x", "y", "z", "0", "1", "2"):
            raise InputError(f"--axes: unknown axis {tok!r} (use x, y, z, optionally -x)")
        out.append(("xyz".index(tok) if tok in "xyz" else int(tok), sign))
    if not 1 <= len(out) <= 2:
        raise InputError("--axes: give one axis (tangential or rate) or two (tangential,radial)")
    return out


def principal_axes(xyz: np.ndarray, kind: str) -> dict:
    """Unit vectors of the swing (tangential or rotation) and radial directions.

    The first principal component of the (mean-removed) samples is the swing direction; for
    accelerations the radial direction is, in the plane orthogonal to it, the one that
    carries the largest mean (r phi'^2 >= 0). For specific force the radial direction is the
    mean (gravity) and the tangential one the largest variance orthogonal to it. Signs: the
    radial direction points to positive mean.
    """
    x = np.asarray(xyz, dtype=float)
    if kind == "specific_force" and np.linalg.norm(x.mean(axis=0)) > 1e-9:
        # gravity dominates the mean: radial = the mean direction (g cos phi along the arm;
        # a start held at an angle tilts it a little); tangential = the largest variance
        # orthogonal to it (a_t may be tiny when r ~ L_eq)
        rad = x.mean(axis=0) / np.linalg.norm(x.mean(axis=0))
        p = x - np.outer(x @ rad, rad)
        c = p - p.mean(axis=0)
        w, v = np.linalg.eigh(c.T @ c / len(c))
        tang = v[:, int(np.argmax(w))]
        tang = tang * (1.0 if tang[np.argmax(np.abs(tang))] > 0 else -1.0)
        return {"tangential": tang, "radial": rad, "explained": (w / w.sum()).tolist()}
    c = x - x.mean(axis=0)
    w, v = np.linalg.eigh(c.T @ c / len(c))
    order = np.argsort(w)[::-1]
    w, v = w[order], v[:, order]
    tang = v[:, 0]
    tang = tang * (1.0 if tang[np.argmax(np.abs(tang))] > 0 else -1.0)
    out = {"tangential": tang, "explained": (w / w.sum()).tolist()}
    if kind != "angular_rate":
        rest = v[:, 1:]
        m = x.mean(axis=0) @ rest
        if np.linalg.norm(m) > 1e-12:
            rad = rest @ (m / np.linalg.norm(m))
        else:
            rad = rest[:, 0]
        out["radial"] = rad
    return out


def orient_normal(rec: Recording, g: float = STANDARD_GRAVITY) -> Recording:
    """A specific-force recording whose normal axis reads about -g at rest, turned over.

    At rest a_n = +g (axis n points along the arm to the pivot). A sensor mounted the other
    way up (or ``--axes`` with the sign the other way) reads a_n near -g: the normal axis is
    inverted, and with it a note in ``meta["notes"]``. The tangential polarity is derived
    from the period by every method, so a_t is left as it is.
    """
    if rec.meta.get("kind", "specific_force") != "specific_force" or len(rec) < 2:
        return rec
    median = float(np.median(rec.a_n))
    if median > -0.5 * g:
        return rec
    meta = dict(rec.meta)
    meta["notes"] = list(meta.get("notes", [])) + [
        f"the normal axis reads {median:.2f} m/s^2 (about -g) at its median: inverted "
        "(a sensor mounted the other way up)"]
    meta["normal_inverted"] = True
    return Recording(rec.t, rec.a_t, -rec.a_n, rec.sample_rate, meta)


def apply_kind(rec: Recording, kind: str | None = None, axes: str | None = None,
               gravity: str | None = None) -> Recording:
    """Set ``a_t``/``a_n`` (or the rate in ``a_t``) from ``meta["xyz"]`` and the kind.

    ``kind`` / ``gravity`` ("included" or "removed") / ``axes`` override the detection.
    Writes ``meta["kind"]``, ``meta["axes"]`` (how the axes were found).
    """
    meta = dict(rec.meta)
    if kind is not None:
        if kind not in KINDS:
            raise InputError(f"unknown kind {kind!r} (known: {', '.join(KINDS)})")
        meta["kind"], meta["kind_source"] = kind, "option"
    k = meta.get("kind", "specific_force")
    if gravity is not None and k != "angular_rate":
        k = "specific_force" if gravity == "included" else "linear_acceleration"
        meta["kind"], meta["kind_source"] = k, "option"
    meta.setdefault("kind", k)
    xyz = meta.get("xyz")
    if xyz is None:
        xyz = np.column_stack([rec.a_t, rec.a_n, np.zeros(len(rec))])
        meta.setdefault("axis_names", ["a_t", "a_n", "-"])
    names = meta.get("axis_names", ["x", "y", "z"])
    if axes:
        spec = parse_axes(axes)
        tv = np.zeros(3)
        tv[spec[0][0]] = spec[0][1]
        info = {"source": "option", "tangential": tv.tolist()}
        at = xyz @ tv
        if len(spec) > 1:
            rv = np.zeros(3)
            rv[spec[1][0]] = spec[1][1]
            an = xyz @ rv
            info["radial"] = rv.tolist()
        elif k != "angular_rate":
            pa = principal_axes(xyz - np.outer(xyz @ tv, tv), k)
            an = xyz @ pa["radial"]
            info["radial"] = pa["radial"].tolist()
        else:
            an = np.zeros(len(rec))
    elif meta.get("xyz") is None:
        at, an = rec.a_t, rec.a_n
        info = {"source": "columns", "tangential": [1.0, 0.0, 0.0], "radial": [0.0, 1.0, 0.0]}
    else:
        pa = principal_axes(xyz, k)
        at = xyz @ pa["tangential"]
        an = xyz @ pa["radial"] if "radial" in pa else np.zeros(len(rec))
        info = {"source": "principal components", "tangential": pa["tangential"].tolist(),
                "explained_variance": pa["explained"]}
        if "radial" in pa:
            info["radial"] = pa["radial"].tolist()
    def label(vec):
        vec = np.asarray(vec)
        j = int(np.argmax(np.abs(vec)))
        return ("-" if vec[j] < 0 else "") + str(names[j]) + (
            "" if abs(vec[j]) > 0.99 else f" ({abs(vec[j]):.2f})")
    info["tangential_label"] = label(info["tangential"])
    if "radial" in info:
        info["radial_label"] = label(info["radial"])
    meta["axes"] = info
    return Recording(rec.t, at, an, rec.sample_rate, meta)
