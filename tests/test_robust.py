"""A user's system as sympy users write it (rationals, pi / 3, numpy scalars), bad input
refused in one line, and nothing lost when a late stage of `certify` fails."""
import json

import numpy as np
import pytest
import sympy as sp
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa import System
from safedoa.problem import schema
from safedoa.problem.systems import InvalidSystem

x, y = sp.symbols("x y")
NUMBERS = [1, 1.0, np.float32(1.0), np.int64(1), sp.Integer(1), sp.Rational(3, 2), sp.Float(1.25), sp.pi / 3]

PENDULUM = '''import sympy as sp
from safedoa import System

x, y = sp.symbols("x y")
dt = sp.Rational(1, 10)
pendulum = System(name="pendulum", states=[x, y],
                  f=[x + dt * y, y + dt * (-sp.sin(x) - sp.Rational(1, 2) * y)],
                  domain=[(-sp.pi, sp.pi), (-3, 3)],
                  g=[1 + sp.Rational(1, 9) - ((x - 1)**2 + (y - 1)**2) / sp.Rational(1, 9)],
                  dt=dt)
'''


def pendulum(**change):
    dt = sp.Rational(1, 10)
    kw = dict(name="pendulum", states=[x, y], f=[x + dt * y, y + dt * (-sp.sin(x) - y / 2)],
              domain=[(-sp.pi, sp.pi), (-3, 3)], g=[1 + sp.Rational(1, 9) - ((x - 1)**2 + (y - 1)**2) * 9], dt=dt)
    return System(**(kw | change))


@pytest.mark.parametrize("number", NUMBERS, ids=lambda v: type(v).__name__)
def test_every_number_becomes_a_python_float(number):
    s = pendulum(dt=number / 10, domain=[(-number, number), (-3 * number, sp.Integer(3))])
    assert type(s.dt) is float and s.dt == pytest.approx(float(number) / 10)
    assert all(type(v) is float for b in s.domain for v in b)
    assert s.domain[0] == (-float(number), float(number))
    assert s.f[0].has(sp.Rational(1, 10)) or s.f[0].has(sp.Float(0.1))  # f stays exact


@pytest.mark.parametrize("change,message", [
    ({"dt": 0}, "dt must be positive"),
    ({"dt": -sp.Rational(1, 10)}, "dt must be positive"),
    ({"dt": sp.Symbol("h")}, "dt must be a real number"),
    ({"dt": sp.I}, "dt must be a real number"),
    ({"domain": [(-1, float("nan")), (-1, 1)]}, r"domain\[0\] hi must be finite"),
    ({"domain": [(0.5, 1), (-1, 1)]}, "the origin is not inside the box X"),
    ({"domain": [(-1, 1)]}, "domain must be 2 pairs"),
    ({"domain": [(-1, 1, 2), (-1, 1)]}, "domain must be pairs"),
    ({"g": [2 - x**2 - y**2]}, "the origin is not strictly safe"),
    ({"f": [x + y / 10, y + sp.Symbol("z")]}, r"f\[1\] uses symbols \['z'\]"),
    ({"f": [x + y / 10, y - sp.sqrt(x + 1) + 1]}, "f is not finite at"),
    ({"f": [x + 1, y]}, "the origin is not an equilibrium"),
    ({"f": [2 * x, y / 2]}, "not Schur"),
])
def test_bad_systems_are_refused_in_one_line_naming_the_problem(change, message):
    with pytest.raises(InvalidSystem, match=message) as info:
        pendulum(**change)
    assert "\n" not in str(info.value)


def test_a_system_written_with_sympy_rationals_certifies_and_checks(tmp_path):
    """The pendulum of a user who writes dt = Rational(1, 10): trained, certified with
    growth and checked from the command line, which shows its progress."""
    spec = tmp_path / "pend.py"
    spec.write_text(PENDULUM)
    out = tmp_path / "pend.json"
    model = tmp_path / "pend.model.npz"
    r = run("train", f"{spec}:pendulum", "--out", model, "--set", "collocation=20000", "--set", "epochs=8",
            "--set", "data=500", "--set", "guided_rounds=0")
    assert r.returncode == 0, r.stderr
    r = run("certify", f"{spec}:pendulum", "--model", model, "--out", out, "--cells", "20000", "--json")
    assert r.returncode in (0, 1), r.stderr
    cert = json.loads(out.read_text())
    assert cert["request"]["grow"]["steps"] == 12 and cert["growth"]["grown_cells"] > 0
    r = run("check", out)  # long work shows progress: a bar per condition and one for the cells
    assert r.returncode == 0 and "check (q): leaves re-proved" in r.stderr and "check: grown cells re-proved" in r.stderr


def test_a_late_failure_keeps_the_model_and_the_levels(tmp_path, vdp_model, monkeypatch):
    """The growth fails after the levels were found: one line, exit 2, no certificate, and a
    partial record with the quadratic certificate and the levels beside it."""
    import safedoa.certificates.grow

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(safedoa.certificates.grow, "grow_region", broken)
    _, model = vdp_model
    out = tmp_path / "vdp.json"
    r = run("certify", "van_der_pol", "--model", model, "--out", out, "--cells", "1000", "--max-boxes", "20000",
            "--json")  # no progress bars
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert "disk on fire" in r.stderr and "kept" in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))
    kept = json.loads((tmp_path / "vdp.partial.json").read_text())
    assert kept["partial"] and not kept["verified"] and kept["c2_quadratic"] > 11 and kept["w2"] > 0
    assert kept["request"]["grow"]["cells"] == 1000
    assert schema.problems(kept, closed=True) == []  # the partial record declares each of its fields


def test_bad_certify_options_are_refused_before_any_work(tmp_path):
    r = run("certify", "van_der_pol", "--out", tmp_path, "--no-grow")
    assert r.returncode == 2 and "is not a file path" in r.stderr
    for bad, said in ((("--steps", "-3"), "--steps: must be positive"), (("--steps", "0"), "--steps: must be positive"),
                      (("--cells", "-5"), "--cells: must be positive"), (("--cells", "0"), "--cells: must be positive"),
                      (("--cells", "many"), "--cells: must be a number, got 'many'"),
                      (("--max-boxes", "0"), "--max-boxes: must be positive"),
                      (("--quad-max-boxes", "-1"), "--quad-max-boxes: must be positive"),
                      (("--stall", "-1"), "--stall: must be at least 0"),
                      (("--split", "7"), "split <= 6"),
                      (("--time-budget", "0"), "--time-budget: must be positive"),
                      (("--time-budget", "nan"), "--time-budget: must be positive"),
                      (("--no-network", "--model", "m.npz"), "use one of them")):
        r = run("certify", "van_der_pol", "--out", tmp_path / "c.json", *bad)
        assert r.returncode == 2 and said in r.stderr, (bad, r.stderr)
    assert not list(tmp_path.iterdir())  # nothing trained, nothing written


def test_every_command_refuses_corrupt_files_in_one_line(vdp_certificates, vdp_model, tmp_path):
    """A corrupt certificate, a truncated leaves file and a model of the wrong dimension:
    each command that reads one says so in one line and exits non-zero."""
    import shutil

    _, path = vdp_certificates["shell"]
    cert = json.loads(path.read_text())
    _, model = vdp_model
    good = tmp_path / "good"
    good.mkdir()
    for f in (path, path.with_name(cert["leaves_file"]), path.with_name(cert["model_file"])):
        shutil.copy(f, good / f.name)
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text(path.read_text()[: len(path.read_text()) // 2])
    truncated = good / path.name
    leaves = good / cert["leaves_file"]
    leaves.write_bytes(leaves.read_bytes()[:1000])
    points = tmp_path / "points.npy"
    np.save(points, np.zeros((3, 2)))
    wrong = tmp_path / "wrong.npz"
    shutil.copy(model, wrong)
    commands = {
        "check corrupt": ("check", corrupt), "member corrupt": ("member", corrupt, points),
        "plot corrupt": ("plot", corrupt, "--out", tmp_path / "f.png"),
        "check truncated leaves": ("check", truncated), "member truncated leaves": ("member", truncated, points),
        "plot truncated leaves": ("plot", truncated, "--out", tmp_path / "g.png"),
        "certify wrong model": ("certify", "power_4d", "--model", wrong, "--out", tmp_path / "p.json"),
        "verify wrong model": ("verify", "power_4d", "--weights", wrong, "--c2", "1", "--w2", "0.5"),
        "evaluate wrong model": ("evaluate", "power_4d", "--model", wrong, "--grid", "3"),
        "levels wrong model": ("levels", "power_4d", "--weights", wrong),
        "export wrong model": ("export", "power_4d", "--weights", wrong, "--c2", "1", "--w2", "0.5",
                               "--out", tmp_path / "exp"),
    }
    for name, args in commands.items():
        r = run(*args)
        assert r.returncode != 0, name
        if name == "check truncated leaves":  # a verdict, not an error: INVALID, and why
            assert "INVALID" in r.stdout and "does not match the certificate's hash" in r.stdout, r.stdout
            continue
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("safedoa") and "Traceback" not in r.stderr, (name, r.stderr)
    assert not (tmp_path / "f.png").exists() and not (tmp_path / "p.json").exists() and not (tmp_path / "exp").exists()


def test_a_certificate_without_its_fields_is_refused(tmp_path):
    for text in ('{"verified": true, "growth": {}}', "[1, 2]"):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        for args in (("check", bad), ("member", bad, tmp_path / "p.npy")):
            r = run(*args)
            assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not a" in r.stderr, (args, r.stderr)


def started(cmd, marker: bytes):
    """A `python -m safedoa` process, once its stderr has shown `marker` (at most 600 s). Its
    SIGINT is the default one, as in a terminal: a shell that starts the tests in the
    background (`cmd &`) ignores SIGINT in them, their children inherit that, and Python then
    raises no KeyboardInterrupt, so the Ctrl-C tests would test nothing."""
    import os
    import signal
    import subprocess
    import sys
    import time

    p = subprocess.Popen([sys.executable, "-m", "safedoa", *cmd], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen, start = b"", time.monotonic()
    os.set_blocking(p.stderr.fileno(), False)
    while marker not in seen and p.poll() is None and time.monotonic() - start < 600:
        seen += p.stderr.read() or b""
        time.sleep(0.05)
    assert marker in seen, seen[-2000:]
    return p


GROWING = b"growth: cells bounded"


def test_ctrl_c_during_the_growth_keeps_the_levels(vdp_model, tmp_path):
    import signal

    _, model = vdp_model
    p = started(["certify", "van_der_pol", "--model", str(model), "--cells", "400000", "--max-boxes", "20000",
                 "--threads", "1", "--out", str(tmp_path / "c.json")], GROWING)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=600)
    last = err.decode().strip().splitlines()[-1]
    assert p.returncode == 130 and "Traceback" not in err.decode(), err[-3000:]
    assert last.startswith("safedoa certify: certify interrupted; kept the model") and "levels" in last, last
    kept = json.loads((tmp_path / "c.partial.json").read_text())
    assert kept["error"] == "interrupted" and kept["w2"] > 0 and not (tmp_path / "c.json").exists()
    assert schema.problems(kept, closed=True) == []


def test_a_certify_killed_during_the_growth_leaves_nothing_half_written(vdp_model, tmp_path):
    """SIGKILL while the cells are bounded: no certificate, leaves or temporary file is left;
    the same command run again certifies exactly what an uninterrupted run certifies."""
    import signal

    _, model = vdp_model
    args = ["certify", "van_der_pol", "--model", str(model), "--cells", "100000", "--max-boxes", "20000"]
    killed = tmp_path / "killed"
    killed.mkdir()
    p = started([*args, "--threads", "1", "--out", str(killed / "c.json")], GROWING)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert sorted(f.name for f in killed.iterdir()) == [], "a killed certify left files"
    outs = {}
    for name in ("again", "whole"):
        folder = killed if name == "again" else tmp_path
        r = run(*args, "--out", folder / "c.json", "--json")
        assert r.returncode == 0, r.stderr
        cert = json.loads((folder / "c.json").read_text())
        with np.load(folder / cert["leaves_file"]) as data:
            arrays = {k: data[k] for k in data.files}
        outs[name] = (cert, arrays)
    (a, la), (b, lb) = outs["again"], outs["whole"]
    same = ("P", "c1", "c2_quadratic", "c2", "w1", "w2", "verified", "request", "areas", "leaves_sha256")
    assert {k: a[k] for k in same} == {k: b[k] for k in same}  # the rest holds wall-clock times
    assert a["growth"]["added_per_round"] == b["growth"]["added_per_round"] and a["growth"]["grown_cells"] > 0
    assert la.keys() == lb.keys() and all(np.array_equal(la[k], lb[k]) for k in la)


def test_a_failure_in_the_growth_rounds_keeps_the_rounds_done(vdp_model, tmp_path, monkeypatch):
    """The rounds before a failing one are a certified region themselves: written, checked."""
    import safedoa.certificates.grow

    calls, covered = [0], safedoa.certificates.grow._Grid.covered

    def failing(self, *args):
        calls[0] += 1
        if calls[0] > 40:  # a few rounds in
            raise MemoryError("out of memory")
        return covered(self, *args)

    monkeypatch.setattr(safedoa.certificates.grow._Grid, "covered", failing)
    _, model = vdp_model
    out = tmp_path / "c.json"
    r = run("certify", "van_der_pol", "--model", model, "--out", out, "--cells", "20000", "--max-boxes", "20000",
            "--json")
    assert r.returncode == 2 and "the growth failed after round" in r.stderr and "MemoryError" in r.stderr, r.stderr
    cert = json.loads(out.read_text())
    assert cert["growth"]["stop"].startswith("failed after round") and cert["growth"]["grown_cells"] > 0
    assert run("check", out).returncode == 0
