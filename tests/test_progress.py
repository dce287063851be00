"""The progress bar: :class:`pendulum_id.cli.progress.ProgressBar` on a fake terminal (drawing,
throttling, the final line, nothing on a non-terminal), the progress the analysis and the
simulator report through their callback, and the commands on a real pseudo-terminal (a bar
on stderr when it is a terminal; nothing with stderr piped or with ``-q``)."""

from __future__ import annotations

import dataclasses
import io
import os
import pty
import select
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_main

import pendulum_id
from pendulum_id.cli import progress as cli_progress
from pendulum_id.cli.progress import ProgressBar
from pendulum_id.core.progress import span
from pendulum_id.sim.simulate import paper_demo_config, simulate, write_csv


class FakeTerminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


class Clock:
    """A clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_bar_draws_label_and_percentage_and_completes_the_line():
    term, clock = FakeTerminal(), Clock()
    with ProgressBar(200, "analyze rec.csv", stream=term, clock=clock) as bar:
        bar.update(50)
        assert term.getvalue().startswith("\ranalyze rec.csv  25% |")
        clock.now += 0.2
        bar.advance(50)
        assert "\ranalyze rec.csv  50% |###############...............| 0:00" in term.getvalue()
        clock.now += 0.2
        bar.update(200)
    text = term.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    last = text.rstrip("\n").rsplit("\r", 1)[1]
    assert last.startswith("analyze rec.csv 100% |" + "#" * 30 + "|")
    assert bar.closed and bar.done == 200.0


def test_bar_redraws_at_most_ten_times_a_second():
    term, clock = FakeTerminal(), Clock()
    bar = ProgressBar(1.0, "x", stream=term, clock=clock)
    for i in range(1, 1001):            # 1000 updates over 1 s of the clock
        clock.now += 0.001
        bar.update(i / 1000)
    draws = term.getvalue().count("\r")
    assert 9 <= draws <= 11, draws
    bar.close()
    assert term.getvalue().count("\r") == draws + 1     # the final line once more


def test_bar_waits_for_its_delay_and_shows_nothing_for_quick_work():
    term, clock = FakeTerminal(), Clock()
    with ProgressBar(1.0, "quick", stream=term, delay=1.0, clock=clock) as bar:
        clock.now += 0.5
        bar.update(1.0)
    assert term.getvalue() == ""
    term, clock = FakeTerminal(), Clock()
    with ProgressBar(1.0, "slow", stream=term, delay=1.0, clock=clock) as bar:
        clock.now += 0.5
        bar.update(0.3)
        assert term.getvalue() == ""
        clock.now += 0.7
        bar.update(0.6)
        assert "slow  60%" in term.getvalue()


def test_unfinished_bar_is_cleared_on_close():
    term, clock = FakeTerminal(), Clock()
    with pytest.raises(KeyboardInterrupt):
        with ProgressBar(10, "interrupted", stream=term, clock=clock) as bar:
            bar.update(4)
            raise KeyboardInterrupt
    text = term.getvalue()
    assert "interrupted  40%" in text and "\n" not in text
    assert text.endswith("\r") and text.rsplit("\r", 2)[1].strip() == ""


def test_nothing_on_a_stream_that_is_not_a_terminal():
    plain = io.StringIO()
    with ProgressBar(1.0, "x", stream=plain) as bar:
        bar.update(0.5)
        bar.update(1.0)
    assert plain.getvalue() == "" and not bar.enabled
    with ProgressBar(1.0, "x", stream=plain, enabled=True) as bar:   # still not a terminal
        bar.update(1.0)
    assert plain.getvalue() == ""
    term = FakeTerminal()
    with ProgressBar(1.0, "x", stream=term, enabled=False) as bar:
        bar.update(1.0)
    assert term.getvalue() == ""


def test_bar_refuses_no_work_and_clips_what_is_done():
    with pytest.raises(ValueError, match="total must be a positive amount of work"):
        ProgressBar(0, "x", stream=FakeTerminal())
    bar = ProgressBar(4, "x", stream=FakeTerminal(), clock=Clock())
    bar.update(9)
    assert bar.done == 4.0
    bar.update(-1)
    assert bar.done == 0.0
    bar.follow(3, 6)
    assert bar.done == 2.0


def test_span_maps_a_stage_onto_its_share():
    seen: list[float] = []
    stage = span(lambda d, t: seen.append(d / t), 0.2, 0.6)
    stage(0, 10)
    stage(5, 10)
    stage(20, 10)                       # clipped
    assert seen == pytest.approx([0.2, 0.4, 0.6], abs=1e-12)
    assert span(None, 0.0, 1.0) is None
    with pytest.raises(ValueError, match="a stage spans"):
        span(lambda d, t: None, 0.7, 0.2)


# ----------------------------------------------------------------------------- the work


@pytest.fixture(scope="module")
def recording():
    cfg = dataclasses.replace(paper_demo_config(), duration=25.0, seed=11)
    return simulate(cfg)[0]


@pytest.mark.parametrize("method", ["paper", "improved"])
def test_analysis_reports_monotone_progress_to_the_end(recording, method, monkeypatch):
    from pendulum_id.methods.base import Method
    monkeypatch.setattr(Method, "run_block", 4096)     # several blocks fed
    seen: list[float] = []
    res = pendulum_id.analyze(recording, radius=0.42, method=method,
                              progress=lambda d, t: seen.append(d / t))
    plain = pendulum_id.analyze(recording, radius=0.42, method=method)
    assert res.to_dict() == plain.to_dict()             # reporting changes nothing
    assert len(seen) >= 5 and seen[-1] == 1.0
    assert all(0.0 <= a <= b <= 1.0 for a, b in zip(seen, seen[1:]))
    if method == "improved":            # the fits report, not the feeding alone
        assert len([f for f in seen if 0.05 < f < 1.0]) >= 5


def test_simulator_reports_the_time_integrated():
    seen: list[float] = []
    cfg = dataclasses.replace(paper_demo_config(), duration=20.0)
    simulate(cfg, progress=lambda d, t: seen.append(d / t))
    assert len(seen) >= 10 and all(a <= b for a, b in zip(seen, seen[1:]))
    assert 0.9 < seen[-1] <= 1.0


# ----------------------------------------------------------------------------- on a terminal


def _read_all(fd: int, proc: subprocess.Popen | None = None, timeout: float = 60.0) -> bytes:
    """Everything written to the pty master ``fd`` until the writer ends."""
    chunks = []
    while True:
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:
            break
        try:
            data = os.read(fd, 4096)
        except OSError:                 # EIO: the slave side is closed
            break
        if not data:
            break
        chunks.append(data)
    return b"".join(chunks)


#: the command in a child process, its bar shown at once (the delay is tested above)
CHILD = ("import sys; import pendulum_id.cli.progress as p; p.SHOW_AFTER = 0.0; "
         "from pendulum_id.cli import main; sys.exit(main(sys.argv[1:]))")


@pytest.fixture(scope="module")
def short_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("progress") / "rec.csv"
    write_csv(simulate(dataclasses.replace(paper_demo_config(), duration=25.0, seed=2))[0],
              path)
    return path


def test_analyze_on_a_terminal_shows_the_bar_reaching_100(short_file):
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-c", CHILD, "analyze", short_file.name,
                             "--radius", "0.42", "--method", "paper"], cwd=short_file.parent,
                            stdout=subprocess.PIPE, stderr=slave,
                            env={**os.environ, "COLUMNS": "100"})
    os.close(slave)
    try:
        shown = _read_all(master).decode()
    finally:
        os.close(master)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0
    assert "analyze rec.csv" in shown and "100% |" + "#" * 30 + "|" in shown, shown
    assert shown.count("\n") == 1       # one line, drawn in place, completed at the end
    assert "Table 2" in out.decode() and "|" not in out.decode()


def test_analyze_with_stderr_piped_prints_nothing_extra(short_file):
    proc = subprocess.run([sys.executable, "-c", CHILD, "analyze", short_file.name,
                           "--radius", "0.42", "--method", "paper"], cwd=short_file.parent,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == "" and "Table 2" in proc.stdout


@pytest.fixture
def terminal_stderr(monkeypatch):
    """A real pty (in this process) and the bar shown at once; yields a function that puts
    stderr on the pty (pytest's capture replaces sys.stderr when the test starts, so the
    test calls it) and returns a reader of what reached the terminal."""
    master, slave = pty.openpty()
    stream = os.fdopen(slave, "w", buffering=1)
    monkeypatch.setattr(cli_progress, "SHOW_AFTER", 0.0)

    def shown() -> str:
        stream.flush()
        out = b""
        while select.select([master], [], [], 0.2)[0]:
            out += os.read(master, 65536)
        return out.decode()

    def attach():
        monkeypatch.setattr(sys, "stderr", stream)
        return shown
    yield attach
    stream.close()
    os.close(master)


def _main(argv) -> int:
    from pendulum_id.cli import main
    return main([str(a) for a in argv])


@pytest.mark.parametrize("command", ["analyze", "report", "simulate"])
def test_commands_draw_on_a_terminal_and_not_with_quiet(tmp_path, terminal_stderr, command,
                                                         monkeypatch):
    shown_on_terminal = terminal_stderr()
    monkeypatch.chdir(tmp_path)
    tmp_path = Path(".")
    rec = tmp_path / "rec.csv"
    cfg = dataclasses.replace(paper_demo_config(), duration=25.0, seed=3)
    write_csv(simulate(cfg)[0], rec)
    argv = {"analyze": ["analyze", rec, "--radius", "0.42", "--method", "paper"],
            "report": ["report", rec, "--radius", "0.42", "--method", "paper", "--no-figures",
                       "-o", tmp_path / "r.html"],
            "simulate": ["simulate", tmp_path / "sim.csv", "--duration", "20"]}[command]
    assert _main(argv) == 0
    shown = shown_on_terminal()
    label = {"analyze": f"analyze {rec}", "report": f"report {rec}",
             "simulate": f"simulate {tmp_path / 'sim.csv'}"}[command]
    assert label in shown and "100% |" in shown and shown.endswith("\n"), shown
    assert _main(argv + ["-q"]) == 0
    assert shown_on_terminal() == ""


def test_quiet_and_not_a_terminal_print_nothing_on_stderr(tmp_path, monkeypatch):
    monkeypatch.setattr(cli_progress, "SHOW_AFTER", 0.0)
    rec = tmp_path / "rec.csv"
    write_csv(simulate(dataclasses.replace(paper_demo_config(), duration=25.0))[0], rec)
    rc, out, err = run_main(["analyze", rec, "--radius", "0.42", "--method", "paper"])
    assert rc == 0 and err == "" and "Table 2" in out
    rc, out, err = run_main(["analyze", rec, "--radius", "0.42", "--method", "paper", "-q"])
    assert rc == 0 and err == "" and out == ""


def test_bad_input_under_a_terminal_is_one_line(tmp_path, terminal_stderr):
    shown_on_terminal = terminal_stderr()
    bad = tmp_path / "flat.csv"
    t = np.arange(0, 20, 0.002)
    bad.write_text("t,a_t,a_n\n" + "".join(f"{x:.3f},0.0,9.81\n" for x in t))
    assert _main(["analyze", bad, "--radius", "0.42", "--method", "paper"]) == 2
    shown = shown_on_terminal()
    lines = [ln for ln in shown.replace("\r", "\n").split("\n") if ln.strip()]
    assert lines and lines[-1].startswith("pendulum-id: error: no swing found"), shown
    assert "Traceback" not in shown
    assert Path(tmp_path).joinpath("out.json").exists() is False
