"""A certificate states what it proves (`safedoa.problem.statement`, `safedoa.certificates.certfile`): the statement
travels in the certificate as data, checking runs no code the certificate names, tampering and
hostile payloads are refused in one line."""
import dataclasses
import json
import math
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from command import run  # safedoa ARGS in this process (tests/command.py)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safedoa import System
from safedoa.check import CertificateError, check_certificate, read_certificate, read_json, sha256
from safedoa.problem.statement import MAX_DEPTH, MAX_NODES, Statement, StatementError, digest_of
from safedoa.problem.systems import REGISTRY, load_system

USER = Path(__file__).parent / "user_systems.py"
USER_SYSTEMS = ["fast", "slow", "three", "flow3", "poly", "flow2"]


def all_systems():
    return [make() for make in REGISTRY.values()] + [load_system(f"{USER}:{name}") for name in USER_SYSTEMS]


@pytest.mark.parametrize("system", all_systems(), ids=lambda s: s.name)
def test_statement_to_expressions_to_statement_is_the_identity(system):
    stated = Statement.of(system, alpha=0.37)
    data = json.loads(json.dumps(stated.to_json()))  # through the file's text
    back = Statement.of_json(data)
    assert back.to_json() == data and back.digest == stated.digest == digest_of(data)
    assert back.f == tuple(system.f) and back.g == tuple(system.g) and back.lyapunov == system.lyapunov
    assert back.box == tuple(system.domain) and back.dt == system.dt
    rebuilt = back.system()  # validated as any system is
    assert back.inputs == system.inputs
    maps = (rebuilt, system) if not system.inputs else (s.at_input(system.U[1] / 3) for s in (rebuilt, system))
    rebuilt_f, system_f = maps  # with inputs, the maps at one input value
    x = np.linspace(system.lo, system.hi, 7)[1:-1]
    for p in x:
        assert np.array_equal(rebuilt_f.evaluate_point(p), system_f.evaluate_point(p))
    assert back.mismatch(Statement.of(system)) is None


def copy_certificate(path: Path, folder: Path, name: str = "c", **changes) -> Path:
    """A copy of the certificate at `path` in `folder`, with its leaves and model beside it,
    its JSON changed by `changes`."""
    cert = read_json(path)
    (folder / f"{name}.leaves.npz").write_bytes((path.parent / cert["leaves_file"]).read_bytes())
    (folder / cert["model_file"]).write_bytes((path.parent / cert["model_file"]).read_bytes())
    out = folder / f"{name}.json"
    out.write_text(json.dumps(cert | {"leaves_file": f"{name}.leaves.npz"} | changes))
    return out


@pytest.fixture
def shell(vdp_certificates):
    """Chapter 6's quick certificate of the shell form with growth: (cert, path)."""
    return vdp_certificates["shell"]


MARKER_SYSTEM = """
import pathlib
import sympy as sp
from safedoa import System
from safedoa.problem.systems import van_der_pol
pathlib.Path(__file__).with_name("marker").write_text("this file ran")
vdp = van_der_pol()
x1, x2 = sp.symbols("x1 x2")
L = x1**2 + x2**2
# the same map as safedoa.problem.systems.van_der_pol, written otherwise (equal after expansion; not
# x2 - 0.1 x2 = 0.9 x2, which sympy rounds to another float than 1 - 0.1)
written_out = System("van_der_pol", [x1, x2], [x1 - 0.1 * x2, x2 + 0.1 * x1 + 0.1 * x2 * (x1 - 1) * (x1 + 1)],
                     [(-2.5, 2.5), (-3.5, 3.5)], vdp.g, 0.1)
"""


def test_checking_runs_no_code_the_certificate_names(shell, tmp_path):
    """A certificate whose system_spec and lyapunov.spec name a file that writes a marker:
    check, member and plot never run it; --system runs it, because the reviewer says so."""
    cert, path = shell
    (tmp_path / "marker_system.py").write_text(MARKER_SYSTEM)
    spec = f"{tmp_path / 'marker_system.py'}:vdp"
    c = copy_certificate(path, tmp_path, system_spec=spec,
                         lyapunov={"spec": f"{tmp_path / 'marker_system.py'}:L", "expr": "x1**2", "level": -math.inf})
    marker = tmp_path / "marker"
    out = run("check", c)
    assert out.returncode == 0 and "VALID" in out.stdout, out.stdout + out.stderr
    assert "its sha256: " + cert["statement_sha256"] in out.stdout and "x1+ = x1 - 0.1*x2" in out.stdout
    assert max(map(len, out.stdout.splitlines()[1:])) <= 80  # the first line names the file as given
    np.save(tmp_path / "points.npy", np.array([[0.1, 0.1], [2.4, -3.4]]))
    assert run("member", c, tmp_path / "points.npy").returncode == 0
    assert run("plot", c, "--out", tmp_path / "c.png", "--grid", "41").returncode == 0
    assert not marker.exists()
    out = run("check", c, "--system", spec)  # the reviewer's explicit choice: the file runs
    assert marker.exists() and out.returncode == 0 and "VALID" in out.stdout, out.stdout + out.stderr
    out = run("check", c, "--system", f"{tmp_path / 'marker_system.py'}:written_out")
    assert out.returncode == 0, out.stdout + out.stderr  # the same f, written otherwise
    out = run("check", c, "--system", "two_machine")
    assert out.returncode == 1 and "obstacles g differs: 1 here, 2 there" in out.stdout, out.stdout
    out = run("check", c, "--lyapunov", f"{tmp_path / 'marker_system.py'}:L")
    assert out.returncode == 1 and "Lyapunov candidate" in out.stdout, out.stdout


def test_the_statement_checked_from_data_re_proves_what_the_file_checked(shell):
    """check from the recorded statement, and check tied to the registered system: the same
    leaves, the same verdict."""
    cert, path = shell
    vdp = dataclasses.replace(load_system("van_der_pol"), domain=[tuple(b) for b in cert["statement"]["box"]])
    alone, tied = check_certificate(path), check_certificate(path, given=Statement.of(vdp))
    assert alone["valid"] and tied["valid"]
    assert alone["conditions"] == tied["conditions"] and alone["cells"] == tied["cells"]
    assert "claim" in alone and "safe ROA" in alone["claim"]


X1, X2 = sp.symbols("x1 x2")
TAMPER = {  # field -> the change: the statement of chapter 6's certificate with that field changed
    "f coefficient + 1e-6": lambda s: {"f": (X1 - (0.1 + 1e-6) * X2, s.f[1])},
    "obstacle moved": lambda s: {"g": (s.g[0].subs({X1: X1 + 1, X2: X2 - sp.Rational(1, 2)}),)},  # to (0, 3/2)
    "box enlarged": lambda s: {"box": ((s.box[0][0], s.box[0][1] + 0.5), s.box[1])},
    "dt changed": lambda s: {"dt": 0.05},
}
# whether the leaves prove the changed statement (None: either way): no condition of the shell
# form or of the growth depends on dt; the obstacle moved from (1, 1) to (0, 3/2) lies in the
# neural core and the grown cells
STILL_PROVED = {"f coefficient + 1e-6": None, "obstacle moved": False, "box enlarged": False, "dt changed": True}


@pytest.mark.parametrize("field", TAMPER)
def test_tampering_with_the_statement_is_refused(shell, tmp_path, field):
    cert, path = shell
    recorded = Statement.of_json(cert["statement"])
    changed = dataclasses.replace(recorded, **TAMPER[field](recorded))
    assert changed.digest != recorded.digest
    stale = check_certificate(copy_certificate(path, tmp_path, "stale", statement=changed.to_json()))
    assert not stale["valid"] and "does not match its digest" in stale["reason"], stale
    # with its digest made again, the leaves are re-proved against the changed statement
    fresh = check_certificate(copy_certificate(path, tmp_path, "fresh", statement=changed.to_json(),
                                               statement_sha256=changed.digest))
    if STILL_PROVED[field] is not None:
        assert fresh["valid"] == STILL_PROVED[field], fresh
    if STILL_PROVED[field] is False:
        reasons = [r.get("reason", "") for r in [fresh, *fresh["conditions"].values(), fresh.get("cells", {})]]
        assert any("not re-proved" in r or "outside X" in r or "covers" in r or "not the statement's X" in r
                   for r in reasons), fresh


def test_a_certificate_without_statement_is_refused_unless_the_reviewer_names_its_system(shell, tmp_path):
    cert, path = shell
    old = copy_certificate(path, tmp_path, "old", format="safedoa-certificate/1", box=cert["statement"]["box"])
    data = json.loads(old.read_text())
    del data["statement"], data["statement_sha256"]
    old.write_text(json.dumps(data))
    out = run("check", old)
    assert out.returncode == 1 and len(out.stdout.splitlines()) == 1, out.stdout
    assert "carries no statement" in out.stdout and "re-run safedoa certify" in out.stdout and "--system" in out.stdout
    out = run("check", old, "--system", "van_der_pol")
    assert out.returncode == 0 and "VALID" in out.stdout, out.stdout


def test_paths_outside_the_folder_limits_and_pickles_are_refused(shell, tmp_path):
    cert, path = shell
    (tmp_path / "sub").mkdir()
    c = copy_certificate(path, tmp_path / "sub")
    moved = tmp_path / "sub" / cert["model_file"]
    away = tmp_path / "away.npz"
    moved.rename(away)
    data = json.loads(c.read_text())
    c.write_text(json.dumps(data | {"model_file": "../away.npz"}))
    with pytest.raises(CertificateError, match="outside the certificate's folder.*--model"):
        read_certificate(c)
    out = run("check", c, "--model", away)  # passed on the command line: the reviewer's choice
    assert out.returncode == 0, out.stdout + out.stderr
    away.rename(moved)
    for claims, what in (({"cells": 10**12}, "beyond the limit"), ({"leaves": {"s": 10**12}}, "beyond the limit"),
                         ({"leaves": {"s": 3}}, "claims 3"), ({"splits": 99}, "beyond the limit")):
        c.write_text(json.dumps(data | {"evidence": data["evidence"] | claims}))
        t = time.perf_counter()
        with pytest.raises(CertificateError, match=what):
            read_certificate(c)
        assert time.perf_counter() - t < 1.0
    c.write_text(json.dumps(data))
    leaves = tmp_path / "sub" / "c.leaves.npz"
    arrays = dict(np.load(leaves)) | {"s_kind": np.array([object()], dtype=object)}
    np.savez(leaves, **arrays)
    c.write_text(json.dumps(data | {"leaves_sha256": sha256(leaves)}))
    with pytest.raises(CertificateError, match="pickles"):
        read_certificate(c)


# ---- hostile payloads -------------------------------------------------------------------------

def base_statement() -> dict:
    return Statement.of(load_system("van_der_pol")).to_json()


def _chain(depth: int) -> dict:
    """f[0] nested `depth` deep: sin(sin(... sin(x1)))."""
    data = base_statement()
    start = len(data["nodes"])
    data["nodes"] += [["sym", "x1"]] + [["sin", start + k] for k in range(depth)]
    data["f"][0] = len(data["nodes"]) - 1
    return data


def _with_node(node) -> dict:
    data = base_statement()
    data["nodes"].append(node)
    data["f"][0] = len(data["nodes"]) - 1
    return data


def _hostile_power(k):
    data = base_statement()
    data["nodes"] += [["sym", "x1"], ["pow", len(data["nodes"]), k]]
    data["f"][0] = len(data["nodes"]) - 1
    return data


HOSTILE = st.one_of(
    st.sampled_from([10**5, MAX_NODES + 1, MAX_DEPTH + 1]).map(_chain),
    st.sampled_from([10**10, -(10**10), 10**100, 65, 2.5, "2"]).map(_hostile_power),
    st.sampled_from(["eval", "exec", "__import__", "Function", "sympify", "Symbol", "gamma", "S"]).map(
        lambda name: _with_node([name, 0])),
    st.sampled_from(["__import__('os').system('true')", "os", "x3", "", "x1 + x2"]).map(
        lambda name: _with_node(["sym", name])),
    st.sampled_from(["nan", "inf", "-inf", "0x1p+1024", "NaN", "__import__('os')", "1e5"]).map(
        lambda text: _with_node(["float", text])),
    st.sampled_from([float("nan"), float("inf"), 1.5, True, "3", None, 10**100]).map(
        lambda v: _with_node(["int", v])),
    st.sampled_from([[1, 0], [2, 4], [1, 1], [0.5, 2]]).map(lambda pq: _with_node(["rat", *pq])),
    st.sampled_from([["add", 5], ["mul"], ["add", 0, 10**6], ["sin", -1], ["pow", 0], "x1", 7, []]).map(_with_node),
    st.sampled_from(["__import__('os')", "x 1", "1x", "a" * 100]).map(
        lambda name: base_statement() | {"states": [name, "x2"]}),
    st.sampled_from([[[-1, float("nan")], [-1, 1]], [[-1, float("inf")], [-1, 1]], [[1, 2], [-1, 1]], [[-1, 1]]]).map(
        lambda box: base_statement() | {"box": box}),
    st.sampled_from([float("nan"), float("inf"), -0.1, 0, "0.1"]).map(lambda dt: base_statement() | {"dt": dt}),
)


@settings(derandomize=True, max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(HOSTILE)
def test_hostile_statements_are_refused_in_one_line_in_bounded_time_and_memory(data):
    tracemalloc.start()
    t = time.perf_counter()
    try:
        with pytest.raises(StatementError) as exc:
            Statement.of_json(data)
        elapsed = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "\n" not in str(exc.value) and len(str(exc.value)) < 400, str(exc.value)
    assert elapsed < 1.0 and peak < 200 * 2**20, (elapsed, peak)


def test_a_certificate_nested_too_deeply_or_naming_code_is_refused(shell, tmp_path):
    cert, path = shell
    deep = tmp_path / "deep.json"
    deep.write_text('{"statement": ' + "[" * 10**5 + "]" * 10**5 + "}")
    t = time.perf_counter()
    with pytest.raises(CertificateError, match="nested too deeply"):
        read_certificate(deep)
    assert time.perf_counter() - t < 1.0
    # sympy would combine x1 * x1 * ... into one power beyond the limit: refused after building
    data = base_statement()
    data["nodes"] += [["sym", "x1"], ["pow", len(data["nodes"]), 64], ["mul", len(data["nodes"]) + 1, len(data["nodes"]) + 1]]
    data["f"][0] = len(data["nodes"]) - 1
    with pytest.raises(StatementError, match="beyond the limit"):
        Statement.of_json(data)
    # an expression written in another (equal) form than certify writes is not the canonical statement
    data = base_statement()
    data["nodes"].append(["add", 0, 0])
    with pytest.raises(StatementError, match="canonical"):
        Statement.of_json(data)


def test_a_system_with_what_a_statement_cannot_record_is_refused():
    x, y = sp.symbols("x y")
    s = System("fine", [x, y], [x / 2, y / 3], [(-1, 1), (-1, 1)])
    precise = dataclasses.replace(s, f=[sp.Float("0.5", 30) * x, y / 3])
    with pytest.raises(StatementError, match="double precision"):
        Statement.of(precise).to_json()
    assert Statement.of(s).mismatch(Statement.of(dataclasses.replace(s, f=[x / 2, y / 3 + y**3 / 10**6]))) \
        .startswith("f[1] differs")


@pytest.mark.parametrize("change, why", [
    (lambda c, s: {"c1": c["c1"] * 1.5}, "closed form"),
    (lambda c, s: {"c2_quadratic": c["c2_quadratic"] * 1.2}, "not re-proved"),
    (lambda c, s: {"quadratic": c["quadratic"] | {"B_radius": [3 * r for r in c["quadratic"]["B_radius"]]}},
     "not inside S"),
    (lambda c, s: {"statement": (t := dataclasses.replace(s, g=(s.g[0].subs(
        {X1: X1 + sp.Rational(1, 2), X2: X2 + sp.Rational(7, 10)}),))).to_json(), "statement_sha256": t.digest},
     "not"),  # the obstacle moved from (1, 1) to (1/2, 3/10), inside {V_P <= c2}: B or a leaf of (q) fails
], ids=["c1 raised", "quadratic c2 raised", "B enlarged", "obstacle moved into the core"])
def test_check_re_proves_the_quadratic_core(shell, tmp_path, change, why):
    """The quadratic core {V_P <= c2} is part of every certified region: check re-proves its
    condition (q) from certify's leaves and derives c1's closed form (Section X-A) again."""
    cert, path = shell
    assert check_certificate(path)["conditions"]["q"] == {"ok": True, "leaves": cert["evidence"]["leaves"]["q"]}
    report = check_certificate(copy_certificate(path, tmp_path, **change(cert, Statement.of_json(cert["statement"]))))
    assert not report["valid"] and not report["conditions"]["q"]["ok"] and why in report["conditions"]["q"]["reason"], report
