#!/usr/bin/env python3
"""Run every shell command of README.md as a user would paste them, in a fresh clone.

The commands of the README's ```sh blocks (in order; a line ending in a backslash continues
on the next) run one after another in one bash session, in a ``git clone`` of the repository
made in a temporary folder, with a ``shared`` link beside the clone (the ``../shared`` the
real-data paths and tests read) when that folder exists. For each command it prints the exit
status and the time taken, and exits 1 if any failed.

Some commands cannot simply run to their end; the script knows them by their text:

- a server or a view that runs until Ctrl-C (``replay ... --web``, ``emulate ... --serve``
  not sent to the background) runs for ``--start-timeout`` seconds and is then sent Ctrl-C
  (SIGINT); it passes if it was still running then ("started") or ended with status 0;
- a command on a serial device that is not there (``--port /dev/ttyUSB0``) or on a phone
  on the network (``--phyphox http://192.168.0.42:8080``) or a Dask scheduler on another
  machine (``--dask tcp://10.0.0.5:8786``) is skipped ("needs the device");
- a command that reads ``../shared`` is skipped when there is no shared folder;
- a command sent to the background (``... &``) is left running; whatever still runs at the
  end is stopped (SIGTERM to the session's process group).

``--collect-only`` runs the README's test command with ``--collect-only`` (every test is
collected, none run): the whole suite takes minutes of both cores.

Usage::

    python3 scripts/check_readme.py                 # the repository this script is in
    python3 scripts/check_readme.py --collect-only --shared /work/shared
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: A command that serves until Ctrl-C (unless sent to the background).
RUNS_UNTIL_STOPPED = (re.compile(r"\bpendulum-id\s+replay\b.*--web\b"),
                      re.compile(r"\bpendulum-id\s+emulate\b.*--serve\b"))
#: A serial device named on the command line.
DEVICE = re.compile(r"--port\s+(/dev/tty(?:USB|ACM|S)\d+)")
#: A phone on the network (phyphox's remote access), not one emulated on this machine.
PHONE = re.compile(r"--phyphox\s+(http://(?!127\.0\.0\.1|localhost)\S+)")
#: A Dask scheduler on another machine (``--dask local`` starts one here).
SCHEDULER = re.compile(r"--dask\s+(tcp://(?!127\.0\.0\.1|localhost)\S+)")


@dataclass
class Command:
    """One command of the README: its text (comments and continuations joined), where it
    starts, and how to run it ("run", "until-stopped", "background" or "skip")."""

    text: str
    line: int
    how: str = "run"
    why: str = ""


def strip_comment(line: str) -> str:
    """``line`` without a trailing ``# comment`` (a # that starts a word, outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def extract(readme: str) -> list[Command]:
    """The commands of every ```sh block of ``readme``, in order."""
    out: list[Command] = []
    in_block = False
    pending, start = "", 0
    for n, raw in enumerate(readme.splitlines(), 1):
        stripped = raw.strip()
        if not in_block:
            in_block = stripped in ("```sh", "```bash", "```shell")
            continue
        if stripped.startswith("```"):
            in_block = False
            continue
        line = strip_comment(raw)
        if not line.strip() and not pending:
            continue
        if not pending:
            start = n
        if line.endswith("\\"):
            pending += line[:-1].strip() + " "
            continue
        out.append(Command((pending + line.strip()).strip(), start))
        pending = ""
    return out


def classify(cmd: Command, shared: Path | None) -> Command:
    """How ``cmd`` is run (see the module's docstring)."""
    dev = DEVICE.search(cmd.text)
    phone = PHONE.search(cmd.text)
    scheduler = SCHEDULER.search(cmd.text)
    if dev and not os.path.exists(dev.group(1)):
        cmd.how, cmd.why = "skip", f"needs the device {dev.group(1)}"
    elif phone:
        cmd.how, cmd.why = "skip", f"needs the phone at {phone.group(1)}"
    elif scheduler:
        cmd.how, cmd.why = "skip", f"needs the Dask scheduler at {scheduler.group(1)}"
    elif "../shared" in cmd.text and shared is None:
        cmd.how, cmd.why = "skip", "needs ../shared (the third-party recordings)"
    elif cmd.text.endswith("&") and not cmd.text.endswith("&&"):
        cmd.how = "background"
    elif any(p.search(cmd.text) for p in RUNS_UNTIL_STOPPED):
        cmd.how = "until-stopped"
    return cmd


def session_script(commands: list[Command], logdir: Path, start_timeout: float) -> str:
    """One bash script running every command in turn, each one's output in its own file
    and its exit status and times in ``status.log``."""
    lines = ["set +e", f"__LOG={shlex.quote(str(logdir / 'status.log'))}"]
    for i, c in enumerate(commands):
        out = shlex.quote(str(logdir / f"out{i:02d}.txt"))
        if c.how == "skip":
            lines.append(f'echo "{i} skip 0 0" >> "$__LOG"')
            continue
        if c.how == "background":
            # sent to the background inside the group: $! is the command itself, as typed
            run = f"{{ {c.text}\n}} > {out} 2>&1 < /dev/null"
        elif c.how == "until-stopped":
            run = f"timeout -s INT {start_timeout:g} {c.text} > {out} 2>&1 < /dev/null"
        else:
            # bash runs the line itself: variables, a sourced venv, && all stay in the session
            run = f"{{ {c.text}\n}} > {out} 2>&1 < /dev/null"
        lines += ["__t0=$EPOCHREALTIME", run,
                  f'echo "{i} $? $__t0 $EPOCHREALTIME" >> "$__LOG"']
    lines += ["exit 0"]          # what still runs in the background is ended by the caller
    return "\n".join(lines) + "\n"


def _end_group(pgid: int, sig: int) -> None:
    """Send ``sig`` to the process group ``pgid`` (the session this script started)."""
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def main(argv: list[str] | None = None) -> int:
    here = Path(__file__).resolve().parents[1]
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repo", type=Path, default=here,
                   help="the repository to clone (its checked-out commit; default: %(default)s)")
    p.add_argument("--shared", type=Path, default=None,
                   help="the folder linked as ../shared beside the clone (default: the "
                        "repository's ../shared when it exists)")
    p.add_argument("--collect-only", action="store_true",
                   help="collect the test suite instead of running it")
    p.add_argument("--start-timeout", type=float, default=15.0, metavar="S",
                   help="seconds a command that runs until Ctrl-C is given (default: 15)")
    p.add_argument("--timeout", type=float, default=3600.0, metavar="S",
                   help="seconds before the whole run is stopped (default: 3600)")
    p.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = p.parse_args(argv)

    shared = args.shared or (args.repo.resolve().parent / "shared")
    shared = shared if shared.is_dir() else None
    readme = (args.repo / "README.md").read_text(encoding="utf-8")
    commands = [classify(c, shared) for c in extract(readme)]
    if args.collect_only:
        for c in commands:
            if re.search(r"-m pytest\b", c.text):
                c.text = re.sub(r"(-m pytest\b[^&|;]*)", r"\1 --collect-only", c.text)
                c.why = "the suite collected, not run (--collect-only)"

    tmp = Path(tempfile.mkdtemp(prefix="check_readme."))
    clone, logdir = tmp / "pendulum-id", tmp / "logs"
    logdir.mkdir()
    subprocess.run(["git", "clone", "-q", str(args.repo), str(clone)], check=True)
    if shared is not None:
        (tmp / "shared").symlink_to(shared.resolve())
    script = session_script(commands, logdir, args.start_timeout)
    (logdir / "session.sh").write_text(script, encoding="utf-8")
    head = subprocess.run(["git", "-C", str(clone), "log", "-1", "--format=%h %s"],
                          capture_output=True, text=True).stdout.strip()
    print(f"README of {args.repo} at {head[:70]}")
    print(f"in {clone} (../shared: {shared or 'absent'}); {len(commands)} commands\n")
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = os.pathsep.join(x for x in env.get("PATH", "").split(os.pathsep)
                                  if not x.endswith((".venv/bin", "venv/bin")))
    t0 = time.monotonic()
    # a session of its own: at the end its process group (what the commands left running in
    # the background) is ended, and only that
    proc = subprocess.Popen(["bash", str(logdir / "session.sh")], cwd=clone, env=env,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        proc.wait(timeout=args.timeout)
    except subprocess.TimeoutExpired:
        print(f"stopped after {args.timeout:g} s")
        _end_group(proc.pid, signal.SIGINT)
        proc.wait()
    _end_group(proc.pid, signal.SIGTERM)
    total = time.monotonic() - t0

    status = {}
    for row in (logdir / "status.log").read_text().splitlines():
        i, rc, a, b = row.split()
        status[int(i)] = (rc, float(a or 0) if rc != "skip" else 0.0,
                          float(b or 0) if rc != "skip" else 0.0)
    failed = 0
    print(f"{'#':>2}  {'result':<9} {'exit':>4} {'time':>7}  command (README line)")
    for i, c in enumerate(commands):
        rc, a, b = status.get(i, ("-", 0.0, 0.0))
        if c.how == "skip":
            result = "skip"
        elif c.how == "until-stopped" and rc in ("124", "0"):
            result = "started" if rc == "124" else "ok"
        elif c.how == "background":
            result = "bg"
        else:
            result = "ok" if rc == "0" else "FAIL"
        failed += result == "FAIL"
        took = f"{b - a:6.1f}s" if b else "      -"
        text = c.text if len(c.text) <= 88 else c.text[:85] + "..."
        print(f"{i:>2}  {result:<9} {rc if rc != 'skip' else '':>4} {took}  {text} (l. {c.line})")
        if c.why:
            print(f"{'':>26}{c.why}")
        if result == "FAIL":
            out = (logdir / f"out{i:02d}.txt")
            tail = out.read_text(errors="replace").splitlines()[-6:] if out.exists() else []
            for ln in tail:
                print(f"{'':>26}| {ln[:110]}")
    print(f"\n{len(commands)} commands, {failed} failed, {total:.0f} s in all")
    if args.keep:
        print(f"kept: {tmp}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
