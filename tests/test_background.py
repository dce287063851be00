"""The worker process of the provisional identifications (methods/eomfit/background.py)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from pendulum_id.methods.eomfit import background


def test_a_call_runs_in_another_process_and_gives_its_value():
    job = background.submit(os.getpid)
    job.wait()
    assert job.done() and job.error is None
    assert isinstance(job.value, int) and job.value != os.getpid()


def test_an_exception_in_the_worker_is_the_jobs_error():
    job = background.submit(int, "not a number")
    job.wait()
    assert isinstance(job.error, ValueError)
    assert "not a number" in str(job.error)
    with pytest.raises(ValueError, match="not a number"):
        job.value


def test_run_here_makes_the_call_at_once():
    assert background.run_here(os.getpid).value == os.getpid()
    job = background.run_here(int, "x")
    assert job.done() and isinstance(job.error, ValueError)


def test_a_script_without_a_main_guard_is_not_run_again_in_the_worker(tmp_path):
    """A worker started by spawn imports the parent's main script; a script with no
    ``if __name__ == "__main__"`` guard would run again there. Its top level prints a line:
    it must be printed once."""
    script = tmp_path / "unguarded.py"
    script.write_text(textwrap.dedent("""
        import os
        from pendulum_id.methods.eomfit import background
        print("top level", flush=True)
        job = background.submit(os.getpid)
        job.wait()
        print("worker", job.value != os.getpid(), job.error, flush=True)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == ["top level", "worker True None"]
    assert "Error" not in out.stderr


def test_the_worker_ends_when_its_parent_is_killed(tmp_path):
    """A parent killed outright (no shutdown) must not leave its worker behind: the worker
    looks for it every PARENT_POLL_S and ends."""
    import time
    script = tmp_path / "killed.py"
    script.write_text(textwrap.dedent("""
        import os, signal
        from pendulum_id.methods.eomfit import background
        if __name__ == "__main__":
            print(background.submit(os.getpid).value, flush=True)
            background.submit(__import__("time").sleep, 60)
            os.kill(os.getpid(), signal.SIGKILL)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == -9
    worker = int(out.stdout.split()[0])
    deadline = time.monotonic() + 10 * background.PARENT_POLL_S + 5.0
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(worker, 9)
        pytest.fail(f"worker {worker} still running after its parent was killed")


def test_a_worker_that_cannot_take_calls_gives_way_to_a_thread(monkeypatch):
    """A worker pool that refuses calls (shut down, or broken by a killed worker) is
    replaced by a thread in this process: the call is still made."""
    import concurrent.futures as cf
    dead = cf.ThreadPoolExecutor(max_workers=1)
    dead.shutdown()
    monkeypatch.setattr(background, "_pool", dead)
    job = background.submit(os.getpid)
    job.wait()
    assert job.value == os.getpid()
    assert isinstance(background._pool, cf.ThreadPoolExecutor) and background._pool is not dead
    background._pool.shutdown()
