"""``scripts/check_readme.py``: the commands it takes from the README (order, continuation
lines, comments) and how it runs each; and that the README's commands come in an order that
can run (a file is made before it is read)."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("check_readme", ROOT / "scripts" / "check_readme.py")
check_readme = importlib.util.module_from_spec(spec)
sys.modules["check_readme"] = check_readme          # dataclasses look their module up
spec.loader.exec_module(check_readme)

SAMPLE = """# title

```sh
pip install -q -e '.[test]' && pytest -q   # the suite
```

text `not a command`

```python
import pendulum_id   # not shell
```

```sh
pendulum-id live --port /dev/ttyUSB9 --radius 0.42 \\
    --json live.json                      # Ctrl-C ends the run
echo "a # inside quotes" # a comment
pendulum-id emulate rec.csv --serve 127.0.0.1:5000 &    # background
pendulum-id replay rec.csv --web 127.0.0.1:8000
pendulum-id analyze ../shared/data/real/x.csv
pendulum-id live --phyphox http://192.168.0.42:8080 --radius 0.26
pendulum-id live --phyphox http://127.0.0.1:8080 --radius 0.26
```
"""


def test_extracts_the_sh_blocks_in_order_with_continuations_and_without_comments():
    cmds = check_readme.extract(SAMPLE)
    assert [c.text for c in cmds] == [
        "pip install -q -e '.[test]' && pytest -q",
        "pendulum-id live --port /dev/ttyUSB9 --radius 0.42 --json live.json",
        'echo "a # inside quotes"',
        "pendulum-id emulate rec.csv --serve 127.0.0.1:5000 &",
        "pendulum-id replay rec.csv --web 127.0.0.1:8000",
        "pendulum-id analyze ../shared/data/real/x.csv",
        "pendulum-id live --phyphox http://192.168.0.42:8080 --radius 0.26",
        "pendulum-id live --phyphox http://127.0.0.1:8080 --radius 0.26"]
    assert [c.line for c in cmds] == [4, 14, 16, 17, 18, 19, 20, 21]


def test_classifies_devices_servers_background_and_shared_data(tmp_path):
    cmds = [check_readme.classify(c, None) for c in check_readme.extract(SAMPLE)]
    assert [c.how for c in cmds] == ["run", "skip", "run", "background", "until-stopped",
                                     "skip", "skip", "run"]
    assert cmds[1].why == "needs the device /dev/ttyUSB9"
    assert cmds[6].why == "needs the phone at http://192.168.0.42:8080"
    assert "../shared" in cmds[5].why
    assert check_readme.classify(check_readme.extract(SAMPLE)[5], tmp_path).how == "run"


def test_session_script_runs_each_command_and_logs_its_status(tmp_path):
    cmds = [check_readme.classify(c, None) for c in check_readme.extract(SAMPLE)]
    script = check_readme.session_script(cmds, tmp_path, 7.0)
    assert "timeout -s INT 7 pendulum-id replay rec.csv --web 127.0.0.1:8000" in script
    assert "{ pendulum-id emulate rec.csv --serve 127.0.0.1:5000 &\n}" in script
    assert script.count('>> "$__LOG"') == len(cmds)
    assert "ttyUSB9" not in script                      # skipped, not run


def test_readme_makes_each_file_before_it_reads_it():
    """Every recording a README command reads is made by an earlier command (or is in the
    repository, or is a third-party recording under ../shared)."""
    cmds = check_readme.extract((ROOT / "README.md").read_text(encoding="utf-8"))
    made: set[str] = set()
    for c in cmds:
        words = c.text.split()
        if words[:2] in (["pendulum-id", "analyze"], ["pendulum-id", "compare"],
                         ["pendulum-id", "report"], ["pendulum-id", "replay"],
                         ["pendulum-id", "emulate"]) and len(words) > 2 \
                and not words[2].startswith("-"):
            src = words[2]
            assert src in made or (ROOT / src).exists() or src.startswith("../shared/"), \
                f"{c.text!r} (README line {c.line}) reads {src} before a command makes it"
        for flag in ("--truth", "--calibration"):
            if flag in words and words[:2] != ["pendulum-id", "simulate"]:
                f = words[words.index(flag) + 1]
                assert f in made or (ROOT / f).exists(), (c.text, f)
        if words[:2] == ["pendulum-id", "simulate"]:
            made.add(words[2])
        made.update(m for m in re.findall(r"--(?:truth|json|raw-out|angle-out) (\S+)", c.text)
                    if words[:2] != ["pendulum-id", "compare"])
    assert {"rec.csv", "counts.csv", "raw.csv"} <= made
