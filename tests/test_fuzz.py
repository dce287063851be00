"""Fuzzing the readers and the calibration loader (hypothesis, seeded, bounded): whatever the
bytes, ``analyze`` exits 0 with a result or 2 with one short line, no traceback, and leaves no
output file behind when it fails."""

from __future__ import annotations

import json

import pytest
from conftest import run_main
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pendulum_id.core.errors import InputError
from pendulum_id.io.readers import load_calibration
from pendulum_id.sim.simulate import SimulationConfig, simulate

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def _base() -> bytes:
    """6 s of the paper's pendulum at 250 Hz (a swing a mutation may or may not spoil)."""
    rec, _ = simulate(SimulationConfig(duration=6.0, rate=250.0, hold=0.5, seed=9))
    rows = ["t,a_t,a_n"] + [f"{t:.4f},{a:.4f},{n:.4f}" for t, a, n in zip(rec.t, rec.a_t, rec.a_n)]
    return ("\n".join(rows) + "\n").encode()


BASE = _base()
TOKENS = [b",", b";", b"\t", b"\n", b"\r", b"\"", b"#", b"-", b"e", b"1e300", b"nan", b"inf",
          b"\x00", b"\xff", b"t", b"a_t", b"(g)", b"[ms]", b" ", b"0", b"9.8", b"1e-300",
          b"," * 50, b"9" * 400]


@st.composite
def mutated(draw):
    data = bytearray(BASE)
    for _ in range(draw(st.integers(1, 6))):
        pos = draw(st.integers(0, len(data)))
        op = draw(st.sampled_from(["insert", "delete", "replace", "truncate"]))
        tok = draw(st.sampled_from(TOKENS) | st.binary(min_size=1, max_size=8))
        if op == "insert":
            data[pos:pos] = tok
        elif op == "delete":
            del data[pos:pos + draw(st.integers(1, 200))]
        elif op == "replace":
            data[pos:pos + len(tok)] = tok
        else:
            del data[pos:]
    return bytes(data)


def _check(tmp_path, argv):
    out = tmp_path / "out.json"
    if out.exists():
        out.unlink()
    rc, stdout, err = run_main(["analyze", *argv, "--json", out, "-q"])
    assert rc in (0, 2), err[-2000:]
    assert "Traceback" not in err
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("pendulum-id: error: "), err[:500]
        assert len(lines[0]) <= 320
        assert not out.exists()
    else:
        assert err == "" and json.loads(out.read_text())["amplitudes"] is not None
    return rc


NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.integers(-10**6, 10**6).map(str),
                    st.sampled_from(["0", "-0", "1e308", "-1e308", "1e-320", "", " ", "9.8", "0,5",
                                     "1e5", "NaN", "+inf", "0x10", "1_000"]))


@st.composite
def fields_changed(draw):
    """The structure kept, some fields replaced: extreme values, stamps out of order."""
    lines = BASE.decode().split("\n")
    for _ in range(draw(st.integers(1, 20))):
        i = draw(st.integers(1, len(lines) - 2))
        cells = lines[i].split(",")
        cells[draw(st.integers(0, 2))] = draw(NUMBERS)
        lines[i] = ",".join(cells)
    return "\n".join(lines).encode()


@pytest.mark.parametrize("method", ["paper", "improved"])
@SETTINGS
@given(data=st.one_of(mutated(), fields_changed()))
def test_mutated_recordings(tmp_path, method, data):
    path = tmp_path / "rec.csv"
    path.write_bytes(data)
    _check(tmp_path, [path, "--radius", "0.42", "--method", method])


def test_the_unmutated_base_is_analysed(tmp_path):
    """The fuzzing starts from a file that works (so the mutations test both outcomes)."""
    path = tmp_path / "rec.csv"
    path.write_bytes(BASE)
    assert _check(tmp_path, [path, "--radius", "0.42", "--method", "paper"]) == 0


@SETTINGS
@given(text=st.one_of(
    st.text(max_size=300),
    st.builds(lambda k, v: f"[{k}]\noffset = {v}\ncounts_per_g = 256\n",
              st.sampled_from(["t", "n", "x", "y", "q", "g"]),
              st.one_of(st.integers(), st.floats(allow_nan=True), st.text(max_size=10))),
    st.builds(lambda d: json.dumps(d), st.recursive(
        st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
        lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c,
                                                             max_size=4), max_leaves=20))))
def test_mutated_calibrations(tmp_path, text):
    for suffix in (".toml", ".json"):
        path = tmp_path / f"cal{suffix}"
        path.write_text(text, encoding="utf-8")
        try:
            cal = load_calibration(path)
        except InputError as exc:
            msg = str(exc)
            assert "\n" not in msg and len(msg) <= 300 and msg.startswith(str(path))
        else:
            assert set(cal) == {"t", "n", "g"}
            assert all(cal[a]["counts_per_g"] >= 1 for a in ("t", "n"))
