"""Many recordings analysed in parallel into one table (``pendulum-id batch``).

One task, :func:`run_one` (a path and the :class:`Settings` -> a :class:`TaskOutput`: the
table's rows and the JSON summary), runs on whichever executor :data:`EXECUTORS` names: in
this process (one worker), local processes (``concurrent.futures``) or a Dask distributed
cluster (the ``[dask]`` extra). A recording the analysis refuses becomes a row with status
``error`` and the one-line message the CLI would print; it never stops the batch.

The output folder holds ``results.parquet`` (the ``[batch]`` extra: pyarrow), one row per
recording (``segment`` null: the figures ``analyze`` reports) and one per segment (``segment``
1, 2, ...: the free-swing analysis's segments, or else each run between a phyphox export's
START/PAUSE boundaries analysed on its own), and ``json/<name>.json``, each recording's JSON
summary (``<name>.run<k>.json`` each run's). The table is
also the manifest of what is done: a recording whose content hash and settings hash match a
row with status ``ok`` or ``error`` is skipped on the next run, so an interrupted batch
resumes. The table is rewritten (atomically) every :data:`FLUSH_EVERY` results and at the
end, also when the batch is interrupted.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import glob
import hashlib
import importlib
import json
import logging
import math
import os
import signal
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pendulum_id import api
from pendulum_id.core import __version__
from pendulum_id.core.config import AnalysisConfig, KalmanConfig
from pendulum_id.core.errors import (
    InputError,
    NoSwingError,
    PendulumIdError,
    one_line,
)
from pendulum_id.core.serialize import json_text
from pendulum_id.core.validation import check_int
from pendulum_id.io.readers import EXPORT_META
from pendulum_id.io.sinks import atomic_write

__all__ = ["COLUMNS", "EXECUTORS", "BatchSummary", "Settings", "TaskOutput", "content_hash",
           "figures_row", "find_recordings", "phyphox_runs", "run_batch", "run_one",
           "settings_from"]

TABLE = "results.parquet"
JSON_DIR = "json"
#: the table is rewritten after this many new results (and at the end)
FLUSH_EVERY = 20
#: how long to try reaching a Dask scheduler
CONNECT_TIMEOUT = "10s"
#: file names a folder of recordings is searched for
RECORDING_SUFFIXES = (".csv", ".txt", ".tsv", ".dat", ".zip")

#: the table's columns and their types (pyarrow type names)
COLUMNS = {
    "path": "string", "segment": "int32", "status": "string", "error": "string",
    "method": "string", "kind": "string", "json": "string",
    "period_s": "float64", "period_se_s": "float64", "T0_s": "float64", "T0_se_s": "float64",
    "delta_per_s": "float64", "delta_se_per_s": "float64",
    "log_decrement": "float64", "log_decrement_se": "float64",
    "damping_ratio": "float64", "damping_ratio_se": "float64",
    "quality_factor": "float64", "quality_factor_se": "float64",
    "tau_s": "float64", "tau_se_s": "float64",
    "n_amplitudes": "int32", "first_amplitude_deg": "float64", "last_amplitude_deg": "float64",
    "t_start": "float64", "t_end": "float64", "release_t": "float64", "stop_t": "float64",
    "g_m_s2": "float64", "g_se_m_s2": "float64", "warnings": "int32",
    "content_hash": "string", "settings_hash": "string", "elapsed_s": "float64",
}
_DAMPING = ("log_decrement", "damping_ratio", "quality_factor", "tau_s")


def _require(module: str, extra: str, what: str):
    """Import an optional dependency, or say which extra installs it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise PendulumIdError(f"{what} needs {module.split('.')[0]}: pip install "
                              f"'pendulum-id[{extra}]'") from None


@dataclass(frozen=True)
class Settings:
    """How every recording of a batch is read and analysed (plain data: picklable).

    Parameters
    ----------
    read : dict
        Keyword arguments of :func:`pendulum_id.api.load` (``rate``, ``columns``, ``kind``,
        ``axes``, ...), None for those not given.
    config : dict
        :class:`~pendulum_id.core.config.AnalysisConfig` fields other than ``sample_rate``
        (``kalman`` as a dict of its fields); the recording's own rate is used.
    given : dict
        The settings the user gave, field -> how (such as ``{"decimation": "--decimation"}``):
        one the method cannot honour is an error.
    """

    read: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    given: dict = field(default_factory=dict)

    def digest(self) -> str:
        """A hash of the settings, the calibration file's content and the package version:
        a changed one means every recording is analysed anew."""
        cal = self.read.get("calibration")
        cal_hash = content_hash(cal) if cal and Path(cal).is_file() else None
        text = json.dumps({"read": self.read, "config": self.config, "given": self.given,
                           "calibration": cal_hash, "version": __version__},
                          sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def analysis_config(self, sample_rate: float) -> AnalysisConfig:
        """The configuration for a recording sampled at ``sample_rate``."""
        kw = dict(self.config)
        if isinstance(kw.get("kalman"), dict):
            kw["kalman"] = KalmanConfig(**kw["kalman"])
        return AnalysisConfig(sample_rate=sample_rate, **kw)


@dataclass
class TaskOutput:
    """What :func:`run_one` gives back: the rows (one per recording, one per segment), the
    JSON summary as text (None for a recording that failed) and that of each phyphox run
    analysed on its own (segment number -> text)."""

    path: str
    rows: list[dict]
    json_text: str | None
    run_json: dict[int, str] = field(default_factory=dict)


def content_hash(path: str | os.PathLike) -> str:
    """SHA-256 (first 16 hex digits) of a file's bytes, or of a folder's files (their paths
    relative to it and their bytes, in name order)."""
    p = Path(path)
    h = hashlib.sha256()
    files = sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else [p]
    for q in files:
        if p.is_dir():
            h.update(str(q.relative_to(p)).encode() + b"\0")
        with q.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()[:16]


def _num(x: Any) -> float | None:
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def figures_row(d: dict) -> dict:
    """The table's figures from one JSON summary (a recording's or a segment's)."""
    head = d.get("headline") or {}
    dm = d.get("damping_figures") or {}
    amps = [a["angle_deg"] for a in d.get("amplitudes") or []]
    row = {k: _num(head.get(k)) for k in ("period_s", "period_se_s", "T0_s", "T0_se_s",
                                          "delta_per_s", "delta_se_per_s")}
    for k in _DAMPING:
        se = "tau_se_s" if k == "tau_s" else f"{k}_se"
        row[k], row[se] = _num(dm.get(k)), _num(dm.get(se))
    row.update(n_amplitudes=len(amps), first_amplitude_deg=_num(amps[0]) if amps else None,
               last_amplitude_deg=_num(amps[-1]) if amps else None,
               t_start=_num(d.get("t_start")), t_end=_num(d.get("t_end")),
               release_t=_num(d.get("release_t")), stop_t=_num(d.get("stop_t")),
               g_m_s2=_num(d.get("g_m_s2")), g_se_m_s2=_num(d.get("g_se_m_s2")),
               warnings=len(d.get("warnings") or []))
    return row


def _empty_row(path: str) -> dict:
    return {k: None for k in COLUMNS} | {"path": path}


def run_one(path: str, settings: Settings) -> TaskOutput:
    """Analyse one recording: the task every executor runs.

    Parameters
    ----------
    path : str
        The recording (a file, a phyphox export folder or zip).
    settings : Settings

    Returns
    -------
    TaskOutput
        Rows with status ``ok`` (the recording's, then one per segment), or one row with
        status ``error`` and the one-line message (a recording the analysis refuses) or
        ``failed`` (anything else going wrong, analysed anew on the next run).
    """
    t0 = time.perf_counter()
    base = _empty_row(path) | {"settings_hash": settings.digest(),
                               "content_hash": _safe_hash(path)}
    try:
        # numerical warnings are no output: a real problem is an error (as in the CLI)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rec = api.load(path, **{k: v for k, v in settings.read.items() if v is not None})
            config = settings.analysis_config(rec.sample_rate)
            method = api.method_for(rec, config, settings.given, source=path)
            try:
                result = method.run(rec.t, rec.a_t, rec.a_n)
            except NoSwingError as exc:     # named as the CLI names it
                raise NoSwingError(f"no swing found in {path}: {exc}") from None
            d = result.to_dict()
            text = json_text(d)
    except PendulumIdError as exc:
        msg = str(exc)
        row = base | {"status": "error",
                      "error": one_line(msg if path in msg else f"{path}: {msg}")}
        row["elapsed_s"] = time.perf_counter() - t0
        return TaskOutput(path, [row], None)
    except Exception as exc:            # noqa: BLE001 - a bug must not stop the batch
        row = base | {"status": "failed",
                      "error": one_line(f"{path}: {type(exc).__name__}: {exc}")}
        row["elapsed_s"] = time.perf_counter() - t0
        return TaskOutput(path, [row], None)
    elapsed = time.perf_counter() - t0
    common = base | {"status": "ok", "method": d.get("method"),
                     "kind": api.recording_kind(rec), "elapsed_s": elapsed}
    rows = [common | figures_row(d)]
    for k, seg in enumerate(d.get("segments") or [], start=1):
        rows.append(common | figures_row(seg) | {"segment": k})
    run_json = {}
    if not d.get("segments"):           # the free-swing analysis splits at pauses itself
        for k, (lo, hi) in enumerate(phyphox_runs(rec), start=1):
            t1 = time.perf_counter()
            row, run_json[k] = _run_row(rec, lo, hi, settings, f"{path} run {k}")
            rows.append(base | row | {"segment": k, "elapsed_s": time.perf_counter() - t1})
    return TaskOutput(path, rows, text, {k: v for k, v in run_json.items() if v is not None})


def phyphox_runs(rec) -> list[tuple[float, float]]:
    """The runs between a phyphox export's START/PAUSE boundaries, (first, last time) each;
    none when the recording has no boundary inside it."""
    t = rec.t
    inner = [b for b in sorted(rec.meta.get("pauses") or []) if t[0] < b < t[-1]]
    if not inner:
        return []
    edges = [float(t[0])] + inner + [float(t[-1])]
    return [(lo, hi) for lo, hi in zip(edges[:-1], edges[1:])]


def _run_row(rec, lo: float, hi: float, settings: Settings, name: str
             ) -> tuple[dict, str | None]:
    """One phyphox run of ``rec`` analysed on its own: its row and its JSON (None when the
    analysis refused it: the row then has status ``error``)."""
    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            sub = api.time_window(rec, lo, hi)
            config = settings.analysis_config(rec.sample_rate)
            try:
                result = api.method_for(sub, config, settings.given, source=name).run(
                    sub.t, sub.a_t, sub.a_n)
            except NoSwingError as exc:
                raise NoSwingError(f"no swing found in {name}: {exc}") from None
            d = result.to_dict()
    except PendulumIdError as exc:
        msg = str(exc)
        return {"status": "error", "error": one_line(msg if name in msg
                                                     else f"{name}: {msg}")}, None
    return ({"status": "ok", "method": d.get("method"), "kind": api.recording_kind(rec)}
            | figures_row(d)), json_text(d)


# -- inputs -----------------------------------------------------------------------------------

def _is_export(folder: Path) -> bool:
    """A phyphox export folder (one recording): its ``time.csv`` or ``meta/`` folder."""
    return (folder / "time.csv").is_file() or (folder / "meta").is_dir()


def _in_folder(folder: Path, skip: Path | None) -> Iterator[Path]:
    for p in sorted(folder.iterdir()):
        if skip is not None and p.resolve() == skip:
            continue
        if p.is_dir():
            yield from ([p] if _is_export(p) else _in_folder(p, skip))
        elif p.suffix.lower() in RECORDING_SUFFIXES and p.name.lower() not in EXPORT_META:
            yield p


def find_recordings(inputs: Sequence[str], skip: str | os.PathLike | None = None
                    ) -> tuple[list[str], list[str]]:
    """The recordings that ``inputs`` name: files, globs, folders (searched for recordings,
    a phyphox export folder taken whole).

    Parameters
    ----------
    inputs : sequence of str
    skip : path, optional
        A folder left out of the search (the batch's own output).

    Returns
    -------
    paths, unmatched
        Absolute paths (each once, in the order found) and the inputs that named nothing.
    """
    skip_p = Path(skip).resolve() if skip is not None else None
    out: dict[str, None] = {}
    unmatched = []
    for item in inputs:
        p = Path(item)
        if p.is_dir() and not _is_export(p):
            found = list(_in_folder(p, skip_p))
        elif p.exists():
            found = [p]
        elif glob.has_magic(item):
            found = []
            for g in sorted(glob.glob(item, recursive=True)):
                q = Path(g)
                found.extend(list(_in_folder(q, skip_p)) if q.is_dir() and not _is_export(q)
                             else [q])
        else:
            found = [p]             # a missing file: its row says so
        if not found:
            unmatched.append(item)
        for q in found:
            out[str(q.resolve())] = None
    return list(out), unmatched


def json_names(paths: Sequence[str]) -> dict[str, str]:
    """A distinct file name for each recording's JSON: its path below the common folder of
    all of them, ``/`` as ``__``, the suffix dropped (a short hash where two would clash)."""
    if not paths:
        return {}
    root = Path(os.path.commonpath([str(Path(p).parent) for p in paths]))
    names: dict[str, str] = {}
    for p in paths:
        rel = Path(p).relative_to(root)
        names[p] = "__".join(rel.with_suffix("").parts) if rel.suffix else "__".join(rel.parts)
    seen: dict[str, int] = {}
    for n in names.values():
        seen[n] = seen.get(n, 0) + 1
    for p, n in names.items():
        if seen[n] > 1:
            names[p] = f"{n}-{hashlib.sha1(p.encode()).hexdigest()[:8]}"
    return {p: n + ".json" for p, n in names.items()}


# -- executors --------------------------------------------------------------------------------

class _Deferred(concurrent.futures.Future):
    """A task run in this process when :meth:`_Inline.as_completed` reaches it."""

    def __init__(self, fn: Callable, args: tuple) -> None:
        super().__init__()
        self.fn, self.args = fn, args

    def __hash__(self) -> int:
        return id(self)


class _Inline:
    """Runs each task in this process, one at a time, when its result is asked for."""

    @staticmethod
    def submit(fn: Callable, *args) -> _Deferred:
        return _Deferred(fn, args)

    @staticmethod
    def as_completed(tasks: Iterable[_Deferred]) -> Iterator[_Deferred]:
        for task in tasks:
            try:
                task.set_result(task.fn(*task.args))
            except Exception as exc:        # noqa: BLE001 - handed on as a lost task
                task.set_exception(exc)
            yield task


@contextlib.contextmanager
def _inline(workers: int, address: str | None):
    yield _Inline(), _Inline.as_completed


def _worker_signals() -> None:
    """In a worker process: Ctrl-C is the parent's to handle (it ends the batch), SIGTERM
    (the parent ending it) ends it at once, whatever handler it inherited."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def _processes(workers: int, address: str | None):
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=workers,
                                                  initializer=_worker_signals)
    try:
        yield pool, concurrent.futures.as_completed
    except BaseException:
        # interrupted: the analyses under way are dropped, not waited for (the executor has
        # no public way to end its workers before Python 3.14's terminate_workers)
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)


def _worker_environ(dask) -> dict:
    """The environment a LocalCluster's nanny gives its workers: Dask's, without its
    MALLOC_TRIM_THRESHOLD_ of 64 kB. That made glibc hand the fit's freed arrays back to
    the system and fault them in again at once: twice the CPU a recording (8 times the
    system time) of the same analyses in a pool of processes (``bench_batch.py``)."""
    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return env


@contextlib.contextmanager
def _dask(workers: int, address: str | None):
    distributed = _require("dask.distributed", "dask", "--dask")
    import dask
    cluster = None
    try:
        if address == "local":
            with dask.config.set({"distributed.nanny.pre-spawn-environ": _worker_environ(dask)}):
                cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                                   processes=True, dashboard_address=None,
                                                   silence_logs=logging.ERROR)
            client = distributed.Client(cluster)
        else:
            client = distributed.Client(address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        if cluster is not None:
            cluster.close()
        raise InputError(f"--dask {address}: cannot reach the scheduler "
                         f"({one_line(str(exc), 120)})") from None

    class _Submit:
        @staticmethod
        def submit(fn: Callable, *args):
            return client.submit(fn, *args, pure=False)

    try:
        yield _Submit(), distributed.as_completed
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


#: executor name -> context manager (workers, address) yielding (an object with
#: ``submit(fn, *args) -> future``, ``as_completed(futures)``)
EXECUTORS = {"inline": _inline, "processes": _processes, "dask": _dask}


# -- the table --------------------------------------------------------------------------------

def _schema():
    pa = _require("pyarrow", "batch", "batch")
    return pa.schema([(name, getattr(pa, typ)()) for name, typ in COLUMNS.items()])


def read_table(path: str | os.PathLike) -> list[dict]:
    """The rows of a results table (empty when there is none)."""
    pq = _require("pyarrow.parquet", "batch", "batch")
    if not Path(path).is_file():
        return []
    try:
        table = pq.read_table(path)
    except Exception as exc:            # noqa: BLE001 - pyarrow's errors have no common base
        raise InputError(f"{path}: not a results table ({one_line(str(exc), 80)})") from None
    rows = table.to_pylist()
    return [_empty_row(r.get("path")) | {k: r[k] for k in COLUMNS if k in r} for r in rows]


def write_table(path: str | os.PathLike, rows: list[dict]) -> None:
    """Write ``rows`` as a Parquet table: to a temporary file, then renamed into place."""
    pa = _require("pyarrow", "batch", "batch")
    pq = _require("pyarrow.parquet", "batch", "batch")
    rows = sorted(rows, key=lambda r: (r["path"], -1 if r["segment"] is None else r["segment"]))
    table = pa.Table.from_pylist([{k: r.get(k) for k in COLUMNS} for r in rows],
                                 schema=_schema())
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


# -- the batch --------------------------------------------------------------------------------

@dataclass
class BatchSummary:
    """What a batch did: counts of recordings analysed (ok, error, failed) and skipped."""

    found: int = 0
    skipped: int = 0
    ok: int = 0
    error: int = 0
    failed: int = 0
    elapsed_s: float = 0.0
    unmatched: list[str] = field(default_factory=list)

    @property
    def done(self) -> int:
        """Recordings analysed in this run."""
        return self.ok + self.error + self.failed


def _done(rows: list[dict], settings_hash: str) -> dict[str, list[dict]]:
    """Rows of the finished recordings (ok or error, not failed) analysed with these
    settings, by path."""
    out: dict[str, list[dict]] = {}
    for r in rows:
        if r["status"] in ("ok", "error") and r["settings_hash"] == settings_hash:
            out.setdefault(r["path"], []).append(r)
    return out


def run_batch(inputs: Sequence[str], out: str | os.PathLike, settings: Settings, *,
              workers: int = 1, dask: str | None = None,
              progress: Callable[[int], Any] | None = None,
              on_result: Callable[[TaskOutput], Any] | None = None) -> BatchSummary:
    """Analyse every recording ``inputs`` name into the folder ``out``.

    Parameters
    ----------
    inputs : sequence of str
        Files, globs and folders (see :func:`find_recordings`).
    out : path
        The output folder (made when missing): ``results.parquet`` and ``json/``.
    settings : Settings
    workers : int
        Local processes (1: in this process), or the workers of ``dask="local"``.
    dask : str, optional
        A Dask scheduler's address (``tcp://host:port``), or ``"local"`` for a LocalCluster
        of ``workers`` processes.
    progress : callable, optional
        Called with the number of recordings to analyse first, then with 1 per result.
    on_result : callable, optional
        Called with each :class:`TaskOutput` once it is stored.

    Returns
    -------
    BatchSummary

    Raises
    ------
    ParameterError
        ``workers`` below 1.
    InputError
        No recording found, the output folder cannot be written, the scheduler cannot be
        reached.
    """
    check_int("workers", workers)
    executor = "dask" if dask is not None else "processes" if workers > 1 else "inline"
    _schema()                                       # the extras are there before any work
    if executor == "dask":
        _require("dask.distributed", "dask", "--dask")
    t0 = time.perf_counter()
    out = Path(out)
    paths, unmatched = find_recordings(inputs, skip=out)
    if not paths:
        raise InputError(f"no recordings found in {', '.join(inputs) or 'no inputs'}")
    table_path = out / TABLE
    settings_hash = settings.digest()
    rows = read_table(table_path)
    done = _done(rows, settings_hash)
    names = json_names(paths)
    summary = BatchSummary(found=len(paths), unmatched=unmatched)
    todo = []
    for p in paths:
        old = done.get(p)
        if old and old[0]["content_hash"] == _safe_hash(p):
            summary.skipped += 1
        else:
            todo.append(p)
    keep, inputs_set = set(paths) - set(todo), set(paths)
    # the table: rows of recordings skipped or not among the inputs, and the new ones
    table = [r for r in rows if (r["path"] in keep and r["status"] != "failed"
                                 and r["settings_hash"] == settings_hash)
             or r["path"] not in inputs_set]
    if progress is not None:
        progress(len(todo))
    pending = 0
    with EXECUTORS[executor](workers, dask) as (pool, as_completed):
        try:
            (out / JSON_DIR).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{out}: cannot write: {exc.strerror or exc}") from None
        in_hand: tuple[TaskOutput, list[Path]] | None = None    # its JSON being written
        try:
            futures = {pool.submit(run_one, p, settings): p for p in todo}
            for fut in as_completed(list(futures)):
                res = _collect(fut, futures[fut], settings_hash)
                if res.json_text is not None:
                    name = names[res.path]
                    files = {None: name} | {k: name.removesuffix(".json") + f".run{k}.json"
                                            for k in res.run_json}
                    texts = {None: res.json_text} | res.run_json
                    for r in res.rows:
                        own = r["segment"] if r["segment"] in files else None
                        r["json"] = f"{JSON_DIR}/{files[own]}" if r["status"] == "ok" \
                            else None
                    in_hand = (res, [out / JSON_DIR / f for f in files.values()])
                    for k, fname in files.items():
                        atomic_write(out / JSON_DIR / fname,
                                     lambda fh, text=texts[k]: fh.write(text + "\n"))
                table.extend(res.rows)
                in_hand = None
                status = res.rows[0]["status"]
                setattr(summary, status, getattr(summary, status) + 1)
                pending += 1
                if pending >= FLUSH_EVERY:
                    write_table(table_path, table)
                    pending = 0
                if on_result is not None:
                    on_result(res)
                if progress is not None:
                    progress(1)
        finally:
            if in_hand is not None and all(f.is_file() for f in in_hand[1]) \
                    and not (table and table[-1] is in_hand[0].rows[-1]):
                table.extend(in_hand[0].rows)       # interrupted once its JSON was written
            write_table(table_path, table)          # what finished, also when interrupted
    summary.elapsed_s = time.perf_counter() - t0
    return summary


def _safe_hash(path: str) -> str | None:
    try:
        return content_hash(path)
    except OSError:
        return None


def _collect(fut, path: str, settings_hash: str) -> TaskOutput:
    """A task's output, or a ``failed`` row when the task itself was lost (a worker died)."""
    try:
        return fut.result()
    except Exception as exc:            # noqa: BLE001 - the executor's errors vary
        row = _empty_row(path) | {"status": "failed", "settings_hash": settings_hash,
                                  "content_hash": _safe_hash(path),
                                  "error": one_line(f"{path}: {type(exc).__name__}: {exc}")}
        return TaskOutput(path, [row], None)


def settings_from(read: dict, config: AnalysisConfig | dict, given: dict) -> Settings:
    """:class:`Settings` from the reading options, a configuration (its ``sample_rate``
    dropped) and the settings given."""
    if isinstance(config, AnalysisConfig):
        config = dataclasses.asdict(config)
    config = {k: v for k, v in config.items() if k != "sample_rate"}
    return Settings(read=dict(read), config=config, given=dict(given))
