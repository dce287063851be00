"""``pendulum-id batch``: one row per recording (and per segment) that matches ``analyze`` of
the same file, errors as rows, resuming, and the same tasks on local processes, a Dask
LocalCluster and a ``dask scheduler`` + ``dask worker`` started here on 127.0.0.1.

The recordings are short (20 s at 200 Hz, the paper's method) and seeded; the truth is the
simulator's.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_main, strict_json
from synth_phone import gyro, motion, true_period, write_phyphox

from pendulum_id import api
from pendulum_id import batch as batch_mod
from pendulum_id.core.errors import ParameterError
from pendulum_id.io.sinks import atomic_write
from pendulum_id.sim.simulate import SimulationConfig, csv_writer, simulate

pq = pytest.importorskip("pyarrow.parquet")

#: three different pendulums (phi0 deg, L_eq m, viscous 1/s, seed)
PENDULUMS = [(-30.0, 0.388, 0.02, 1), (25.0, 0.30, 0.04, 2), (-20.0, 0.50, 0.03, 3)]
ARGS = ["--method", "paper", "--radius", "0.42"]
BAD_LINE = "t,a_t,a_n\n0,1,2\nx,1,2\n"


def _write(path: Path, phi0: float, length: float, viscous: float, seed: int):
    cfg = SimulationConfig(phi0_deg=phi0, length_eq=length, radius=0.42, viscous=viscous,
                           hold=1.0, duration=20.0, rate=200.0, noise=0.03, seed=seed)
    rec, truth = simulate(cfg)
    atomic_write(path, csv_writer(rec))
    return truth


@pytest.fixture
def data(tmp_path):
    """A folder of three simulated recordings and one broken file: (folder, truths)."""
    folder = tmp_path / "data"
    folder.mkdir()
    truths = {}
    for k, p in enumerate(PENDULUMS):
        path = folder / f"r{k}.csv"
        truths[str(path)] = _write(path, *p)
    (folder / "bad.csv").write_text(BAD_LINE)
    return folder, truths


def table(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def by_path(rows: list[dict]) -> dict[str, dict]:
    """The recording rows (segment null) by path."""
    return {r["path"]: r for r in rows if r["segment"] is None}


FIGURES = [c for c, typ in batch_mod.COLUMNS.items() if typ in ("float64", "int32")
           and c not in ("segment", "elapsed_s")]


def assert_same_figures(a: dict, b: dict) -> None:
    for c in FIGURES:
        if a[c] is None or b[c] is None:
            assert a[c] is None and b[c] is None, c
        else:
            assert a[c] == pytest.approx(b[c], rel=1e-12, abs=1e-15), c


def test_rows_and_json_match_analyze_and_the_truth(data, tmp_path):
    folder, truths = data
    out = tmp_path / "res"
    rc, stdout, err = run_main(["batch", folder, "--out", out, "--workers", "2", *ARGS])
    assert rc == 1, err                     # bad.csv's error row: the table, and status 1
    assert "4 recordings: 4 analysed (3 ok, 1 error, 0 failed), 0 unchanged" in stdout
    rows = by_path(table(out))
    assert sorted(rows) == sorted([str(folder / "bad.csv"), *truths])
    for path, truth in truths.items():
        row = rows[path]
        assert row["status"] == "ok" and row["error"] is None and row["method"] == "paper"
        res = api.analyze(path, radius=0.42, method="paper")
        expected = batch_mod.figures_row(res.to_dict())
        assert_same_figures(row, {**row, **expected})
        T = true_period(truth, 1.0, 20.0)
        assert row["period_s"] == pytest.approx(T, rel=0.01)
        assert 0 < row["period_se_s"] < 0.01 and row["delta_se_per_s"] > 0
        assert row["n_amplitudes"] == len(res.turning_points) > 10
        assert row["content_hash"] == batch_mod.content_hash(path)
        # the recording's JSON is analyze's
        assert strict_json(out / row["json"]) == json.loads(res.to_json())
    # a broken file: its row holds the one line analyze prints, and the batch went on
    bad = rows[str(folder / "bad.csv")]
    rc, _, err = run_main(["analyze", folder / "bad.csv", *ARGS])
    assert rc == 2
    assert bad["status"] == "error" and bad["json"] is None
    assert bad["error"] == err.strip().removeprefix("pendulum-id: error: ")
    assert sorted(os.listdir(out / "json")) == ["r0.json", "r1.json", "r2.json"]
    assert [p for p in os.listdir(out) if p.endswith(".tmp")] == []
    # run again: nothing to do, and nothing new failed
    rc, stdout, err = run_main(["batch", folder, "--out", out, "--workers", "2", *ARGS])
    assert (rc, err) == (0, "")
    assert "4 recordings: 0 analysed (0 ok, 0 error, 0 failed), 4 unchanged" in stdout


def run(folder, out, on_result=None, progress=None, **config):
    """The batch in this process, the paper's method (and ``config``)."""
    settings = batch_mod.Settings(config={"radius": 0.42, "method": "paper", **config})
    return batch_mod.run_batch([str(folder)], out, settings, workers=1, on_result=on_result,
                               progress=progress)


def test_rerun_skips_unchanged_and_redoes_what_changed(data, tmp_path):
    folder, truths = data
    out = tmp_path / "res"
    first = run(folder, out)
    assert (first.ok, first.error, first.skipped) == (3, 1, 0)
    before = by_path(table(out))
    again = run(folder, out)
    assert (again.done, again.skipped) == (0, 4)
    assert by_path(table(out)) == before                 # elapsed_s too: nothing recomputed
    # one recording changes: only it is analysed anew
    changed = str(folder / "r1.csv")
    _write(Path(changed), 35.0, 0.30, 0.04, 9)
    third = run(folder, out)
    assert (third.ok, third.skipped) == (1, 3)
    after = by_path(table(out))
    assert after[changed]["content_hash"] != before[changed]["content_hash"]
    expected = batch_mod.figures_row(api.analyze(changed, radius=0.42, method="paper")
                                     .to_dict())
    assert_same_figures(after[changed], {**after[changed], **expected})
    assert {p: r for p, r in after.items() if p != changed} == \
        {p: r for p, r in before.items() if p != changed}
    # changed settings: everything anew
    fourth = run(folder, out, mode1_threshold_deg=12.0)
    assert (fourth.done, fourth.skipped) == (4, 0)
    assert len({r["settings_hash"] for r in table(out)}) == 1
    assert table(out)[0]["settings_hash"] != before[changed]["settings_hash"]


def test_an_interrupted_batch_leaves_a_consistent_table_and_resumes(data, tmp_path,
                                                                    monkeypatch):
    folder, _ = data
    out = tmp_path / "res"
    monkeypatch.setattr(batch_mod, "FLUSH_EVERY", 1)
    seen = []

    def stop_after_two(res):
        seen.append(res.path)
        # written as it goes: the table on disk holds every result so far
        assert sorted(by_path(table(out))) == sorted(seen)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(folder, out, on_result=stop_after_two)
    rows = by_path(table(out))
    assert sorted(rows) == sorted(seen)
    for r in rows.values():
        assert r["json"] is None or (out / r["json"]).is_file()
    assert [p for p in os.listdir(out) if p.endswith(".tmp")] == []
    rest = run(folder, out)
    assert (rest.skipped, rest.done) == (2, 2)
    assert len(by_path(table(out))) == 4


def test_a_task_that_breaks_is_a_failed_row_and_is_tried_again(data, tmp_path, monkeypatch):
    folder, _ = data
    out = tmp_path / "res"
    real = api.method_for

    def broken(rec, config, given=(), source=None):
        if source.endswith("r1.csv"):
            raise RuntimeError("a bug")
        return real(rec, config, given, source)

    monkeypatch.setattr(api, "method_for", broken)
    calls = []
    first = run(folder, out, progress=calls.append)
    assert (first.ok, first.error, first.failed) == (2, 1, 1)
    assert calls == [4, 1, 1, 1, 1]                      # the total, then one per result
    row = by_path(table(out))[str(folder / "r1.csv")]
    assert row["status"] == "failed" and row["json"] is None
    assert row["error"] == f"{folder / 'r1.csv'}: RuntimeError: a bug"
    monkeypatch.setattr(api, "method_for", real)
    again = run(folder, out)
    assert (again.ok, again.skipped) == (1, 3)
    assert by_path(table(out))[str(folder / "r1.csv")]["status"] == "ok"


def test_sigterm_ends_the_batch_with_the_table_of_what_finished(tmp_path):
    folder = tmp_path / "data"
    folder.mkdir()
    _write(folder / "r00.csv", *PENDULUMS[0])
    for k in range(1, 5):                                # copies: the batch takes each alike
        shutil.copy(folder / "r00.csv", folder / f"r{k:02d}.csv")
    out = tmp_path / "res"
    # local processes and the improved method (slower): the signal comes while they work
    proc = subprocess.Popen([sys.executable, "-m", "pendulum_id.cli", "batch", str(folder),
                             "--out", str(out), "--workers", "2", "--radius", "0.42"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        # a JSON in place (not a temporary file still being written: ".NAME.XXXX.tmp")
        if (out / "json").is_dir() and any(not f.startswith(".") and f.endswith(".json")
                                            for f in os.listdir(out / "json")):
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the batch finished before the signal")        # a very fast machine
    assert proc.returncode == 130 and err.strip() == "pendulum-id: interrupted", err
    rows = by_path(table(out))
    assert 1 <= len(rows) < 5
    assert all(r["status"] == "ok" and (out / r["json"]).is_file() for r in rows.values())


def _phyphox_runs(folder: Path) -> list[tuple[float, object]]:
    """A phyphox export folder of three gyroscope runs and its time.csv (as
    tests/test_segments.py makes it); the runs' (start, truth)."""
    parts, bounds, t0, truths = [], [], 0.0, []
    for k, (phi0, dur) in enumerate([(20.0, 12.0), (25.0, 10.0), (15.0, 11.0)]):
        tr = motion(phi0_deg=phi0, duration=dur, hold=0.5, viscous=0.08, seed=k)
        parts.append(np.column_stack([t0 + tr.t, gyro(tr, seed=10 + k)]))
        truths.append((t0, tr))
        t0 += tr.t[-1] + 0.01
        bounds.append(t0 - 0.005)
    d = np.vstack(parts)
    folder.mkdir(parents=True)
    write_phyphox(folder / "raw_data.csv", d[:, 0], d[:, 1:], "angular_rate")
    (folder / "time.csv").write_text(
        '"event","experiment time","system time","system time text"\n'
        + '"START",0.0,0,"x"\n' + "".join(f'"PAUSE",{v:.9E},0,"x"\n"START",{v:.9E},0,"x"\n'
                                          for v in bounds[:-1]))
    return truths


def test_one_row_per_segment_of_a_phyphox_export(tmp_path):
    export = tmp_path / "data" / "gyro_export"
    truths = _phyphox_runs(export)
    out = tmp_path / "res"
    rc, _, err = run_main(["batch", tmp_path / "data", "--out", out, "--workers", "1", "-q"])
    assert rc == 0, err
    rows = table(out)
    assert {r["path"] for r in rows} == {str(export)}             # the folder: one recording
    d = strict_json(out / rows[0]["json"])
    segs = [r for r in rows if r["segment"] is not None]
    assert [r["segment"] for r in segs] == [1, 2, 3] == list(range(1, len(d["segments"]) + 1))
    for row, seg, (t0, tr) in zip(segs, d["segments"], truths):
        assert row["status"] == "ok" and row["method"] == "freeswing"
        assert row["period_s"] == pytest.approx(seg["headline"]["period_s"], rel=1e-12)
        assert row["period_s"] == pytest.approx(
            true_period(tr, seg["t_start"] - t0, seg["t_end"] - t0), rel=3e-3)
        assert row["delta_se_per_s"] > 0
    whole = next(r for r in rows if r["segment"] is None)
    longest = segs[d["longest_segment"]]
    assert whole["period_s"] == longest["period_s"] and whole["t_start"] == longest["t_start"]


def test_one_row_per_run_of_a_specific_force_phyphox_export(tmp_path):
    """Accelerometer runs with gravity: the recording analysed whole (as analyze does), and
    each START/PAUSE run on its own, as ``analyze --t-start --t-end`` of the same file."""
    export = tmp_path / "data" / "acc_export"
    export.mkdir(parents=True)
    parts, bounds, t0, truths = [], [], 0.0, []
    for k, phi0 in enumerate((-30.0, 25.0)):
        rec, truth = simulate(SimulationConfig(phi0_deg=phi0, duration=15.0, rate=100.0,
                                               noise=0.01, seed=3 + k))
        xyz = np.column_stack([rec.a_t, rec.a_n, np.zeros(len(rec))]) / 9.80665
        parts.append(np.column_stack([t0 + rec.t, xyz]))
        truths.append((t0, truth))
        t0 += rec.t[-1] + 0.01
        bounds.append(t0 - 0.005)
    d = np.vstack(parts)
    write_phyphox(export / "raw_data.csv", d[:, 0], d[:, 1:], "specific_force", "g")
    (export / "time.csv").write_text(
        '"event","experiment time","system time","system time text"\n"START",0.0,0,"x"\n'
        f'"PAUSE",{bounds[0]:.9E},0,"x"\n"START",{bounds[0]:.9E},0,"x"\n')
    out = tmp_path / "res"
    rc, _, err = run_main(["batch", tmp_path / "data", "--out", out, "--workers", "1", "-q",
                           *ARGS])
    assert rc == 0, err
    rows = table(out)
    assert [r["segment"] for r in rows] == [None, 1, 2]
    assert all(r["status"] == "ok" and r["path"] == str(export) for r in rows)
    whole = api.analyze(str(export), radius=0.42, method="paper").to_dict()
    assert_same_figures(rows[0], {**rows[0], **batch_mod.figures_row(whole)})
    edges = [None, bounds[0], None]                      # from the start, to the end
    for row, (start, truth), lo, hi in zip(rows[1:], truths, edges[:-1], edges[1:]):
        alone = api.analyze(str(export), radius=0.42, method="paper", t_start=lo, t_end=hi)
        assert_same_figures(row, {**row, **batch_mod.figures_row(alone.to_dict())})
        T = np.mean([p["period_s"] for p in truth.periods()])
        assert row["period_s"] == pytest.approx(T, rel=0.01)
        got = strict_json(out / row["json"])
        assert {k: v for k, v in got.items() if k != "source"} == \
            {k: v for k, v in json.loads(alone.to_json()).items() if k != "source"}


def _compare_with_one_process(folder: Path, out: Path, tmp_path: Path) -> None:
    ref = tmp_path / "ref"
    run(folder, ref)
    got, want = by_path(table(out)), by_path(table(ref))
    assert sorted(got) == sorted(want)
    for p in want:
        assert got[p]["status"] == want[p]["status"] and got[p]["error"] == want[p]["error"]
        assert_same_figures(got[p], want[p])


def test_dask_local_cluster(data, tmp_path):
    pytest.importorskip("dask.distributed")
    folder, _ = data
    out = tmp_path / "res"
    rc, stdout, err = run_main(["batch", folder, "--out", out, "--dask", "local",
                                "--workers", "2", *ARGS])
    assert rc == 1, err
    assert "4 analysed (3 ok, 1 error, 0 failed)" in stdout
    _compare_with_one_process(folder, out, tmp_path)


def test_the_local_clusters_workers_keep_glibcs_trimming():
    """Dask's nannies set MALLOC_TRIM_THRESHOLD_=65536, under which a recording's analysis
    took twice the CPU; the LocalCluster that ``--dask local`` starts leaves it out (and
    keeps the rest of Dask's environment: one BLAS thread a worker)."""
    pytest.importorskip("dask.distributed")
    import os

    from pendulum_id import batch
    with batch._dask(1, "local") as (pool, as_completed):
        env = pool.submit(lambda: dict(os.environ)).result(timeout=60)
    assert "MALLOC_TRIM_THRESHOLD_" not in env
    assert env.get("OPENBLAS_NUM_THREADS") == "1"


def test_dask_scheduler_and_worker_processes(data, tmp_path):
    pytest.importorskip("dask.distributed")
    dask = Path(sys.executable).parent / "dask"
    if not dask.exists():
        pytest.skip("the dask command is not installed")
    folder, _ = data
    sched_file = tmp_path / "scheduler.json"
    # both at once: the worker waits for the scheduler's file
    procs = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for cmd in ([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0",
                          "--no-dashboard", "--scheduler-file", str(sched_file)],
                         [str(dask), "worker", "--scheduler-file", str(sched_file),
                          "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
                          "--no-dashboard"])]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.1)                                 # the file is written whole
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        out = tmp_path / "res"
        rc, stdout, err = run_main(["batch", folder, "--out", out, "--dask", address, *ARGS])
        assert rc == 1, err
        assert "4 analysed (3 ok, 1 error, 0 failed)" in stdout
    finally:
        for p in reversed(procs):                       # the worker first, then its scheduler
            p.terminate()
            p.wait(timeout=30)
    _compare_with_one_process(folder, out, tmp_path)


# -- bad input: one line, exit 2, nothing written -----------------------------------------------

def one_error(argv, *expected):
    rc, out, err = run_main(argv)
    assert rc == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err, err
    for e in expected:
        assert e in err, err
    return err


def test_bad_input(data, tmp_path, monkeypatch):
    folder, _ = data
    out = tmp_path / "res"
    one_error(["batch", tmp_path / "nothing*.csv", "--out", out, *ARGS],
              "no recordings found", "nothing*.csv")
    one_error(["batch", folder, "--out", out, "--radius", "-1"], "radius")
    one_error(["batch", folder, "--out", out, "--method", "paper", "--decimation", "0"],
              "decimation")
    with pytest.raises(SystemExit, match="2"):
        run_main(["batch", folder, "--out", out, "--workers", "0"])
    assert not out.exists()
    monkeypatch.setattr(batch_mod, "CONNECT_TIMEOUT", "1s")
    one_error(["batch", folder, "--out", out, "--dask", "tcp://127.0.0.1:9", *ARGS],
              "--dask tcp://127.0.0.1:9: cannot reach the scheduler")
    with pytest.raises(ParameterError, match="workers must be an integer >= 1, got 0"):
        batch_mod.run_batch([str(folder)], out, batch_mod.Settings(), workers=0)


def test_without_the_extras_the_message_names_them(data, tmp_path, monkeypatch):
    folder, _ = data
    out = tmp_path / "res"
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    one_error(["batch", folder, "--out", out, "--dask", "local", *ARGS],
              "--dask needs dask", "pip install 'pendulum-id[dask]'")
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    one_error(["batch", folder, "--out", out, *ARGS],
              "batch needs pyarrow", "pip install 'pendulum-id[batch]'")
    assert not (out / "results.parquet").exists()
