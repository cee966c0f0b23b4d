"""`safedoa check` proves the claim it prints, whatever the file says (the obligations of
`safedoa.check.obligations`).

The mutation suite: from genuine certificates of every form (the paper form, the shell form
with growth and split cells, a Lyapunov core, a robust one with growth), every numeric field
of the JSON and every array of the evidence is mutated in the directions that enlarge a claim
or weaken a margin (scaled up and down, its sign flipped, +inf, NaN, dropped, duplicated,
reordered), the statement's digest and the files' sha256 recomputed as an attacker would.
Every mutant is refused by check, or `member`'s region of it (`region.load_region`, on the
same points) is no larger than the genuine one; a mutant whose region is larger must be
refused by check. Beside it, the hostile inputs: each refused in one line, within bounds."""
from __future__ import annotations

import copy
import hashlib
import io
import json
import os
import resource
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from safedoa.certificates.certfile import write_certificate
from safedoa.certificates.region import load_region
from safedoa.check import OBLIGATIONS, CertificateError, check_certificate, read_certificate
from safedoa.problem import schema
from safedoa.problem.statement import digest_of
from safedoa.problem.systems import System, van_der_pol_mu

x1, x2, nu = sp.symbols("x1 x2 nu")
# parts of a certificate's JSON that record how it was made, not what it claims: mutated too
# (their mutants must leave the region as it is), their first PER_RECORD numbers only, so that
# the suite stays quick
RECORDS = ("times", "areas", "request", "levels", "conditions", "network", "quadratic/times", "growth/times",
           "lyapunov/search_s", "growth/added_per_round", "growth/cells_per_split")
PER_RECORD = 2
STATEMENT_NUMBERS = ("box", "dt", "disturbances")  # of the statement (its nodes: tests/test_statement.py)
POINTS = 3000


def pendulum():
    """A damped pendulum with its energy as L (a Lyapunov core)."""
    h = sp.Rational(1, 20)
    return System("pendulum", (x1, x2), [x1 + h * x2, x2 - h * (sp.sin(x1) + x2 / 2)], [(-3, 3), (-3, 3)],
                  dt=0.05, lyapunov=1 - sp.cos(x1) + x2**2 / 2)


@pytest.fixture(scope="module")
def genuine(vdp_certificates, tmp_path_factory):
    """{form: path}: genuine certificates, each alone in a folder with its files."""
    from safedoa.certificates.grow import Growth
    from safedoa.certificates.pipeline import certify

    root = tmp_path_factory.mktemp("genuine")
    out = {}
    for form in ("paper", "shell"):
        cert, path = vdp_certificates[form]
        (root / form).mkdir()
        for f in (path, path.with_name(cert["leaves_file"]), path.with_name(cert["model_file"])):
            shutil.copy(f, root / form / f.name)
        out[form] = root / form / path.name
    for form, (system, grow) in {"lyapunov": (pendulum(), None),
                                 "robust": (van_der_pol_mu(0.2), Growth(cells=4000, split=1))}.items():
        (root / form).mkdir()
        out[form] = write_certificate(*certify(system, None, grow=grow, grid=21), root / form / "c.json")
    return out


# ---- the mutants ---------------------------------------------------------------------------

def _numbers(obj, path=()):
    """(path, value) of every number in a JSON value, records cut to PER_RECORD numbers."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return []
    if isinstance(obj, (int, float)):
        return [(path, obj)]
    items = obj.items() if isinstance(obj, dict) else enumerate(obj)
    out = []
    for k, v in items:
        if path == () and k == "statement":
            out += [p for s in STATEMENT_NUMBERS if s in v for p in _numbers(v[s], (k, s))]
            continue
        found = _numbers(v, path + (k,))
        key = "/".join(map(str, path + (k,)))
        out += found[:PER_RECORD] if any(key == r or key.startswith(r + "/") for r in RECORDS) else found
    return out


def _set(data, path, value=None, drop=False):
    *head, last = path
    for k in head:
        data = data[k]
    if drop:
        del data[last]
    else:
        data[last] = value


def json_mutants(cert: dict):
    """(name, mutated JSON) for every number: x2, x0.5, -x, +inf, NaN, x + 1 for integers,
    dropped; every list of numbers duplicated at its end and reversed."""
    for path, v in _numbers(cert):
        name = "/".join(map(str, path))
        ops = {"x2": v * 2, "x0.5": v / 2 if isinstance(v, float) else v // 2, "-x": -v, "+inf": float("inf"),
               "nan": float("nan")}
        if isinstance(v, int):
            ops["+1"] = v + 1
        for op, new in ops.items():
            if new == v and op != "nan":
                continue
            m = copy.deepcopy(cert)
            _set(m, path, new)
            yield f"{name} {op}", m
        m = copy.deepcopy(cert)
        _set(m, path, drop=True)
        yield f"{name} dropped", m
    lists = {p[:-1] for p, _ in _numbers(cert) if isinstance(p[-1], int)}
    for path in sorted(lists, key=str):
        node = cert
        for k in path:
            node = node[k]
        for op, new in (("duplicated", node + node[-1:]), ("reversed", node[::-1])):
            if new != node:
                m = copy.deepcopy(cert)
                _set(m, path, new)
                yield f"{'/'.join(map(str, path))} {op}", m


def array_mutants(arrays: dict):
    """(name, mutated arrays) for every array of the evidence: its first element scaled up and
    down, negated, +inf and NaN (floats), +1 and -1 (integers); its first row dropped and
    duplicated; the rows reversed; the array dropped."""
    for k, a in arrays.items():
        first = (0,) * a.ndim
        ops = {"x2": a[first] * 2, "x0.5": a[first] / 2 if a.dtype.kind == "f" else a[first] // 2, "-x": -a[first]}
        ops |= {"+inf": np.inf, "nan": np.nan} if a.dtype.kind == "f" else {"+1": a[first] + 1, "-1": a[first] - 1}
        for op, v in ops.items():
            b = a.copy()
            b[first] = v
            if not np.array_equal(a, b, equal_nan=True) or op == "nan":
                yield f"{k}[0] {op}", arrays | {k: b}
        for op, b in (("row 0 dropped", a[1:]), ("row 0 duplicated", np.concatenate([a[:1], a])),
                      ("reversed", a[::-1].copy())):
            yield f"{k} {op}", arrays | {k: b}
        yield f"{k} dropped", {j: v for j, v in arrays.items() if j != k}


def write_mutant(genuine_path: Path, cert: dict, arrays: dict | None, out: Path) -> Path:
    """The mutant at `out`, as an attacker writes it: its leaves file (`arrays`, or the genuine
    one) and model beside it, every sha256 and the statement's digest recomputed."""
    cert = copy.deepcopy(cert)
    folder = genuine_path.parent
    out.parent.mkdir(parents=True, exist_ok=True)
    if cert.get("model_file") and (folder / str(cert["model_file"])).is_file():
        shutil.copy(folder / cert["model_file"], out.parent / cert["model_file"])
    if isinstance(cert.get("leaves_file"), str) and (out.parent / cert["leaves_file"]).exists():
        arrays = None  # made beside it already
    if arrays is not None:
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        (out.parent / "m.leaves.npz").write_bytes(buf.getvalue())
        cert["leaves_file"], cert["leaves_sha256"] = "m.leaves.npz", hashlib.sha256(buf.getvalue()).hexdigest()
        cert["evidence"] = cert.get("evidence", {}) | {"leaves": {k[:-3]: len(v) for k, v in arrays.items()
                                                                  if k.endswith("_lo")},
                                                       "cells": len(arrays.get("cells_index", ()))}
    elif cert.get("leaves_file") and not (out.parent / cert["leaves_file"]).exists():
        shutil.copy(folder / cert["leaves_file"], out.parent / cert["leaves_file"])
    if isinstance(cert.get("statement"), dict):
        try:
            cert["statement_sha256"] = digest_of(cert["statement"])
        except (TypeError, ValueError):
            pass
    out.write_text(json.dumps(cert))
    return out


def inside(path, x) -> np.ndarray | None:
    """`member`'s answer on the points x, or None where it refuses the certificate."""
    try:
        return load_region(path).contains(x)[0]
    except (CertificateError, ValueError):
        return None


def refused(path) -> bool:
    try:
        return not check_certificate(path)["valid"]
    except (CertificateError, ValueError):  # NotACertificate, a model file that is not one
        return True


@pytest.mark.parametrize("form", ["paper", "shell", "lyapunov", "robust"])
def test_every_claim_enlarging_mutant_is_refused(genuine, form, tmp_path):
    """The mutation suite (the module's docstring): no mutant whose region is larger on the
    points is accepted by check; the claim's own enlargements are among the refused."""
    path = genuine[form]
    cert = json.loads(path.read_text())
    c = read_certificate(path)
    assert form != "shell" or (c.claim.growth and c.claim.growth.split >= 1), "the shell form grows split cells"
    assert form != "lyapunov" or c.claim.lyapunov is not None
    assert form != "robust" or (c.statement.disturbances and c.claim.growth)
    lo, hi = c.statement.lo, c.statement.hi
    x = lo + (hi - lo) * np.random.default_rng(0).random((POINTS, len(lo)))
    base = inside(path, x)
    assert base is not None and base.sum() > 0.05 * POINTS
    arrays = c.arrays()
    counts = {"mutants": 0, "refused": 0, "no larger": 0}
    larger_accepted, names = [], set()
    mutants = [(n, m, None) for n, m in json_mutants(cert)] + [(n, cert, a) for n, a in array_mutants(arrays)]
    for name, m, a in mutants:
        p = write_mutant(path, m, a, tmp_path / "m" / "c.json")
        member = inside(p, x)
        counts["mutants"] += 1
        if member is not None and not (member & ~base).any():
            counts["no larger"] += 1
        elif refused(p):  # member refuses (check's reader and relations), or its region is larger
            counts["refused"] += 1
            names.add(name)
        else:
            larger_accepted.append(name)
        shutil.rmtree(p.parent)
    print(f"{form}: {counts}")
    assert not larger_accepted, f"{form}: claim-enlarging mutants accepted: {larger_accepted}"
    assert {"c2_quadratic x2", "c2_quadratic +inf", "quadratic/eps -x", "P/0/0 x0.5", "q_lo row 0 dropped"} <= names
    assert counts["refused"] >= 80, counts


def test_the_issue_forgeries_are_refused_naming_the_obligation(genuine, tmp_path):
    """The forgeries that printed VALID before the obligations: c2 = 1e300 (shell and paper
    forms), eps < 0 (shell, the quadratic certificate, the Lyapunov core): each INVALID, the
    reason naming the obligation, and member refuses the claim."""
    cases = {"shell": [({"c2": 1e300, "w2": 0.9}, "neural levels"), ({"eps": -10.0}, "neural margin"),
                       ({"quadratic": {"eps": -1e6}}, "quadratic margin")],
             "paper": [({"c2": 1e300, "w1": 9.0, "w2": 10.0}, "neural levels"), ({"w1": 0.95, "w2": 0.9}, "neural levels")],
             "lyapunov": [({"lyapunov": {"eps": -10.0}}, "Lyapunov core")]}
    for form, changes in cases.items():
        cert = json.loads(genuine[form].read_text())
        for k, (change, key) in enumerate(changes):
            m = copy.deepcopy(cert)
            for f, v in change.items():
                m[f] = m[f] | v if isinstance(v, dict) else v
            p = write_mutant(genuine[form], m, None, tmp_path / f"{form}{k}" / "c.json")
            report = check_certificate(p)
            assert not report["valid"] and report["failed"] == key and key in report["reason"], (form, change, report)
            with pytest.raises(CertificateError, match=key):
                load_region(p)


def test_every_obligation_the_check_discharges_is_listed_and_a_genuine_certificate_discharges_them(genuine):
    keys = {o.key for o in OBLIGATIONS}
    report = check_certificate(genuine["shell"])
    assert report["valid"], report
    done = [o["key"] for o in report["obligations"]]
    assert set(done) <= keys and len(done) == len(set(done))
    assert {"neural levels", "neural margin", "(q)", "(a), (b), (c) or (s)", "cells re-proved", "closed form"} <= set(done)
    robust = check_certificate(genuine["robust"])
    assert robust["valid"] and "disturbances" in [o["key"] for o in robust["obligations"]], robust


def test_every_genuine_certificate_follows_the_schema_field_by_field(genuine):
    """The paper and shell forms, the Lyapunov core without a network, the robust grown one:
    each field declared (safedoa/problem/schema.py), each of its declared type."""
    for form, path in genuine.items():
        assert schema.problems(json.loads(path.read_text()), closed=True) == [], form


# ---- hostile inputs ------------------------------------------------------------------------

def run_check(path, limit_s=60, memory=8 * 2**30):
    """`safedoa check PATH` in a process held to `memory` bytes of address space (numpy and
    sympy map more than they touch) and `limit_s` seconds: (returncode, stdout, stderr, seconds)."""
    import time

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))

    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "safedoa", "check", str(path)], capture_output=True, text=True,
                         timeout=limit_s, preexec_fn=cap, env=os.environ | {"PYTHONWARNINGS": "ignore"})
    return out.returncode, out.stdout, out.stderr, time.perf_counter() - t


def _hostile(genuine, tmp_path) -> dict:
    """{what: path} of the hostile inputs, made from the genuine shell certificate."""
    from safedoa.problem.statement import Statement

    src = genuine["shell"]
    cert = json.loads(src.read_text())
    out = {}

    def put(name, data, leaves=None):
        return write_mutant(src, data, leaves, tmp_path / name / "c.json")

    (tmp_path / "zero").mkdir()
    os.symlink("/dev/zero", tmp_path / "zero" / "c.json")
    out["a symlink to /dev/zero"] = tmp_path / "zero" / "c.json"
    (tmp_path / "fifo").mkdir()
    os.mkfifo(tmp_path / "fifo" / "c.json")  # nothing ever writes to it
    out["a FIFO"] = tmp_path / "fifo" / "c.json"
    st = Statement.of_json(cert["statement"]).to_json()
    nodes, cur = st["nodes"], st["nodes"].index(["sym", "x1"])
    for k in range(26):  # a DAG of sin/cos sums: 2^26 nodes written out as a tree
        nodes += [["sin" if k % 2 else "cos", cur], ["add", len(nodes), cur]]
        cur = len(nodes) - 1
    out["a DAG statement 26 levels deep"] = put("dag", cert | {"statement": st | {"g": [cur]}})
    n = 14  # a linear system in 14 states, its quadratic core's grids bounded (3^14 boxes before)
    xs = sp.symbols(f"x1:{n + 1}")
    big = Statement.of(System("fourteen", xs, [x / 2 for x in xs], [(-1.0, 1.0)] * n))
    (tmp_path / "big").mkdir()
    np.savez(tmp_path / "big" / "m.leaves.npz", q_lo=-np.ones((1, n)), q_hi=np.ones((1, n)), q_kind=np.ones(1, np.int8))
    out["14 states"] = write_certificate(
        {"model_file": None, "P": np.eye(n).tolist(), "c1": 0.01, "c2_quadratic": 0.5, "w2": None, "verified": False,
         "quadratic": {"eps": 1e-6, "B_radius": [0.5] * n}, "c2": None, "w1": None, "eps": 1e-6,
         "lyapunov": None, "growth": {"shape": [1] * n, "lo": [-1.0] * n, "hi": [1.0] * n, "steps": 1},
         "statement": big.to_json(), "statement_sha256": big.digest},
        {"q": (-np.ones((1, n)), np.ones((1, n)), np.ones(1, np.int8))}, tmp_path / "big" / "c.json")
    out["growth.shape = [100000, 100000]"] = put("shape", cert | {"growth": cert["growth"] | {"shape": [100000, 100000]}})
    (tmp_path / "bomb").mkdir()  # 128 MB of zeros, compressed to 128 KB, under headers that declare 4.8 GB
    with zipfile.ZipFile(tmp_path / "bomb" / "m.leaves.npz", "w", zipfile.ZIP_DEFLATED) as z:
        for name in ("s_lo", "s_hi"):
            with z.open(f"{name}.npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False,
                                                          "shape": (150_000_000, 2)})
                for _ in range(64):
                    fh.write(bytes(2**20))
    digest = hashlib.sha256((tmp_path / "bomb" / "m.leaves.npz").read_bytes()).hexdigest()
    out["a leaves .npz that declares 4.8 GB"] = put("bomb", cert | {
        "leaves_file": "m.leaves.npz", "leaves_sha256": digest,
        "evidence": {"leaves": {"s": 150_000_000}, "cells": 0, "splits": 0}})
    out['"c2": "abc"'] = put("type", cert | {"c2": "abc"})
    out['"verified": "yes"'] = put("verified", cert | {"verified": "yes"})
    out["a name with escape bytes"] = put("name", cert | {"statement": st | {"name": "vdp\x1b[2J\x07"}})
    return out


INVALID = ("14 states",)


def test_hostile_inputs_are_refused_in_one_line_within_bounds(genuine, tmp_path):
    """Each refused with exit 2 and one line on stderr naming the problem (INVALID, exit 1,
    for the certificate that reads), within an address space of 8 GiB and a minute, before any
    worker starts; no control character a certificate holds reaches the terminal."""
    worst = 0.0
    for what, path in _hostile(genuine, tmp_path).items():
        rc, out, err, seconds = run_check(path)
        worst = max(worst, seconds)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if what in INVALID:  # a certificate that reads, and fails an obligation: INVALID (exit 1) saying which
            assert rc == 1 and "INVALID (obligation" in out.splitlines()[0], (what, rc, out, err)
        else:
            assert rc == 2 and len(lines) == 1 and lines[0].startswith("safedoa check: error:"), (what, rc, out, err)
        said = out + ("" if what in INVALID else err.strip())  # (the progress bars draw with \r on stderr)
        assert not any((ord(ch) < 32 and ch != "\n") or ord(ch) == 127 for ch in said), (what, said)
        assert "Dask" not in out + err, (what, out, err)
    print(f"hostile inputs: the slowest refused in {worst:.1f} s")


ENGINE = ("safedoa.enclosures.bounds", "safedoa.enclosures.netbounds", "safedoa.search.verify", "safedoa.certificates.grow", "safedoa.enclosures.reach", "safedoa.enclosures.affine",
          "safedoa.enclosures.taylor2", "safedoa.learning.learner", "torch")


def test_check_imports_none_of_the_engine_and_bounds_every_function_a_system_may_use(genuine):
    """A check of a certificate with a network and grown cells, in a fresh process, imports
    none of the engine's modules (nor torch); the functions the checker bounds are the ones
    `safedoa.problem.symbolic` lets a system use (sqrt: a power of 1/2 in sympy)."""
    from safedoa.check.intervals import FUNCTIONS as OWN
    from safedoa.problem.symbolic import FUNCTIONS

    code = ("import sys; from safedoa.check import check_certificate; "
            f"assert check_certificate({str(genuine['shell'])!r})['valid']; "
            "print(' '.join(sorted(m for m in sys.modules if m.startswith(('safedoa', 'torch')))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert "safedoa.check.verdict" in out and not [m for m in out if m.startswith(ENGINE)], out
    assert {f.__name__ for f in FUNCTIONS} == set(OWN) - {"sqrt"}


def test_a_system_with_tan_certifies_and_checks(tmp_path):
    """tan, which `safedoa.problem.symbolic` lets a system use, is bounded by the checker too: a
    system with tan certifies, grows and checks VALID."""
    from safedoa.certificates.grow import Growth
    from safedoa.certificates.pipeline import certify

    h = sp.Rational(1, 10)
    system = System("tan_pendulum", (x1, x2), [x1 + h * x2, x2 - h * (sp.tan(x1 / 2) + x2)], [(-2, 2), (-2, 2)], dt=0.1)
    path = write_certificate(*certify(system, None, grow=Growth(cells=2000), grid=21), tmp_path / "c.json")
    report = check_certificate(path)
    assert report["valid"] and report["cells"]["cells"] > 0, report


@pytest.mark.parametrize("n", [1, 2, 4, 14, 32])
def test_the_quadratic_cores_grids_are_bounded_in_any_dimension(n):
    """The grids over B (x Theta) and Theta have at most MAX_BOXES boxes, the tables' counts
    kept where they fit (3^14 = 4.8 million boxes in 14 states before); the closed form on a
    14-state linear system is derived on them."""
    from safedoa.check import Checker, Claim
    from safedoa.check.quadratic import MAX_BOXES, PER_AXIS, per_axis, quadratic_core
    from safedoa.problem.statement import Statement

    assert per_axis(n) ** n <= MAX_BOXES and per_axis(n) >= 1
    assert n not in PER_AXIS or per_axis(n) == PER_AXIS[n]
    if n == 14:
        xs = sp.symbols(f"x1:{n + 1}")
        st = Statement.of(System("fourteen", xs, [x / 2 for x in xs], [(-1.0, 1.0)] * n))
        claim = Claim.of({"P": np.eye(n).tolist(), "c1": 0.2, "c2_quadratic": 0.9, "quadratic": {
            "eps": 1e-6, "B_radius": [0.5] * n}}, n)
        assert quadratic_core(Checker(st.states, st.f, st.g, claim.P, [], []), claim, st) is None
