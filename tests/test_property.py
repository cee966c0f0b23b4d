"""Property-based: small 2-D systems written as users write them, their numbers in every
type a user may pass (int, float, numpy scalars, sympy Integer, Rational, Float, pi / k),
through `safedoa train` and `safedoa certify` with small budgets. Each case ends in a
certificate that `safedoa check` accepts, or in one line that names the problem; a
traceback fails the test. The generated cases are derandomised (the same ones every run)."""
import json

import pytest
from command import run  # safedoa ARGS in this process (tests/command.py)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

CASES = 30
SEEN = {"cases": 0, "certified": 0, "refused": []}

# (value, how a user writes it)
WRITTEN = [
    lambda p, q: (p / q, f"{p / q!r}"),
    lambda p, q: (p / q, f"np.float64({p / q!r})"),
    lambda p, q: (p / q, f"sp.Rational({p}, {q})"),
    lambda p, q: (p / q, f"sp.Float({p / q!r})"),
    lambda p, q: (p / q, f"sp.Integer({p}) / {q}"),
    lambda p, q: (p / q, f"np.int64({p}) / np.int64({q})"),
]


@st.composite
def number(draw, lo: int, hi: int, q: int):
    """A rational p / q with lo <= p <= hi, written in one of the ways of WRITTEN."""
    p = draw(st.integers(lo, hi))
    return draw(st.sampled_from(WRITTEN))(p, q)


@st.composite
def system_source(draw):
    """The text of a user's file defining `mine`: x+ = a x + c y, y+ = -c x + a y + k x^2
    (Schur: a^2 + c^2 < 1), a box with sides written in any type, maybe an obstacle, maybe
    dt; sometimes a mistake a user makes."""
    a, c, k = draw(number(3, 7, 10)), draw(number(0, 3, 10)), draw(number(0, 4, 10))
    box = [draw(number(8, 20, 10)) for _ in range(4)]
    bounds = [(f"-({box[0][1]})", box[1][1]), (f"-({box[2][1]})", box[3][1])]
    if draw(st.booleans()):
        bounds[0] = ("-sp.pi / 3", "sp.pi / 3")
    mistake = draw(st.sampled_from([None] * 4 + ["nan", "origin", "box", "dt"]))
    obstacle = draw(st.booleans())
    dt = draw(st.sampled_from([None, "sp.Rational(1, 10)", "0.05", "np.float32(0.1)", "1"]))
    fy = f"-({c[1]}) * x + ({a[1]}) * y + ({k[1]}) * x**2"
    if mistake == "nan":
        fy += " + sp.sqrt(x + sp.Rational(1, 2)) - sp.sqrt(sp.Rational(1, 2))"
    g = "[1 + sp.Rational(1, 50) - ((x - sp.Rational(1, 2))**2 + (y - sp.Rational(1, 2))**2)]" if obstacle else "[]"
    if mistake == "origin":
        g = "[2 - x**2 - y**2]"
    if mistake == "box":
        bounds[1] = ("sp.Rational(1, 10)", "2")
    if mistake == "dt":
        dt = "-sp.Rational(1, 10)"
    return mistake, f'''import numpy as np
import sympy as sp
from safedoa import System

x, y = sp.symbols("x y")
mine = System(name="mine", states=[x, y], f=[({a[1]}) * x + ({c[1]}) * y, {fy}],
              domain=[({bounds[0][0]}, {bounds[0][1]}), ({bounds[1][0]}, {bounds[1][1]})],
              g={g}, dt={dt})
'''


def one_line_error(r):
    lines = r.stderr.strip().splitlines()
    return r.returncode == 2 and len(lines) == 1 and lines[0].startswith("safedoa") and "Traceback" not in r.stderr


@pytest.mark.xdist_group("property")
@settings(max_examples=CASES, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(case=system_source())
def test_generated_user_systems_certify_or_say_why_in_one_line(case, tmp_path):
    mistake, source = case
    SEEN["cases"] += 1
    folder = tmp_path / f"case{SEEN['cases']}"
    folder.mkdir()
    spec = folder / "mine.py"
    spec.write_text(source)
    model, out = folder / "mine.npz", folder / "mine.json"
    r = run("train", f"{spec}:mine", "--out", model, "--set", "collocation=3000", "--set", "epochs=3",
            "--set", "data=300", "--set", "guided_rounds=0")
    if r.returncode != 0:
        assert one_line_error(r), (source, r.stderr)
        assert mistake is not None, f"a good system was refused: {r.stderr}\n{source}"
        SEEN["refused"].append(r.stderr.strip())
        return
    assert mistake is None, f"a bad system ({mistake}) was accepted\n{source}"
    r = run("certify", f"{spec}:mine", "--model", model, "--out", out, "--cells", "3000", "--max-boxes", "3000",
            "--json")
    assert r.returncode in (0, 1) and "Traceback" not in r.stderr, (source, r.stderr)
    cert = json.loads(out.read_text())
    assert "growth" in cert and cert["c2_quadratic"] > 0
    c = run("check", out, "--json")
    assert c.returncode == 0 and json.loads(c.stdout)["valid"], (source, c.stdout)
    SEEN["certified"] += 1


@pytest.mark.xdist_group("property")
def test_the_generated_cases_ran():
    """Runs after the property test in the same process (xdist keeps a file's tests on one
    worker, see conftest.py): every case ended one of the two ways, and both ways occurred."""
    if SEEN["cases"] == 0:
        pytest.skip("run together with the property test")
    print(f"{SEEN['cases']} generated cases: {SEEN['certified']} certified and checked, "
          f"{len(SEEN['refused'])} refused: {sorted(set(SEEN['refused']))}")
    assert SEEN["certified"] + len(SEEN["refused"]) == SEEN["cases"]
    assert SEEN["certified"] > 0 and SEEN["refused"]
