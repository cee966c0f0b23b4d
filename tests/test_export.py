"""Exports for dReal (SMT2) and alpha-beta-CROWN (VNN-LIB + ONNX), and the dReal backend."""
import dataclasses
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa.certificates.certificate import conditions, functions
from safedoa.enclosures.network import load_model
from safedoa.exports import dreal_backend
from safedoa.exports.export import export, onnx_model, outputs, parse_sexpr, smt2_counterexample, vnnlib_counterexample
from safedoa.problem.systems import load_system
from safedoa.reports.paper import AUTHOR_SPECS
from safedoa.search.verify import FALSIFIED, VERIFIED, Budget, verify

SYSTEMS = ["van_der_pol", "two_machine", "power_4d"]
DREAL_OK, DREAL_WHY = dreal_backend.available()


def _authors(reference, name):
    """The system on the box of the authors' specs, their network, P and their conditions."""
    spec = AUTHOR_SPECS[name]
    sys_ = dataclasses.replace(load_system(name), domain=spec["box"])
    path = reference / f"{name}.npz"
    mlp, P = load_model(path, sys_.n), np.load(path)["P"]
    fns = functions(sys_, mlp, P, crown=False)
    conds = conditions(sys_, fns, spec["c2"], spec["a"], spec["w2"], eps=0.0, shell_from=spec["b"])
    return sys_, spec, fns, conds


def _onnx_run(model, x):
    sess = ort.InferenceSession(model.SerializeToString())
    return np.concatenate([sess.run(None, {"X": p[None, :]})[0] for p in x])


@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("dtype,tol", [("float64", 1e-10), ("float32", 2e-4)])
def test_onnx_model_matches_the_torch_functions(reference, name, dtype, tol):
    sys_, _, fns, conds = _authors(reference, name)
    names = outputs(conds.values())
    assert names[:2] == ["dW", "W"] and "V" in names  # the authors' order: Y0 = dW, Y1 = W
    x = np.random.default_rng(1).uniform(sys_.lo, sys_.hi, (64, sys_.n))
    y = _onnx_run(onnx_model(fns, names, sys_.n, dtype), x.astype(dtype))
    with torch.no_grad():
        ref = np.stack([fns[k](torch.from_numpy(x)).numpy() for k in names], 1)
    assert y.shape == ref.shape
    np.testing.assert_allclose(y, ref, atol=tol, rtol=tol)


@pytest.mark.parametrize("name", ["van_der_pol", "two_machine"])
def test_engine_counterexample_satisfies_the_exported_negation(reference, name, tmp_path):
    sys_, _, fns, conds = _authors(reference, name)
    export(conds, tmp_path, dtype="float64")
    model = onnx_model(fns, outputs(conds.values()), sys_.n, "float64")
    r = verify(conds["c"], Budget(boxes=10_000_000))
    assert r.status == FALSIFIED  # as the audit of the authors' networks found
    x = np.array(r.counterexample)
    assert smt2_counterexample((tmp_path / "c.smt2").read_text(), x)
    assert vnnlib_counterexample((tmp_path / "c.vnnlib").read_text(), x, _onnx_run(model, x[None])[0])
    # on random points, at loose levels (many counterexamples), the exported formulas agree
    # with the condition's own float64 re-check
    c2 = AUTHOR_SPECS[name]["c2"]
    pts = np.random.default_rng(0).uniform(sys_.lo, sys_.hi, (120, sys_.n))
    for k, (levels, c) in enumerate([((c2, 0.6, 0.99), "a"), ((c2, 0.6, 0.99), "c"), ((4 * c2, 0.1, 0.3), "b")]):
        cond = conditions(sys_, fns, *levels)[c]
        export({c: cond}, tmp_path / str(k), dtype="float64")
        smt, vnn = (tmp_path / str(k) / f"{c}.smt2").read_text(), (tmp_path / str(k) / f"{c}.vnnlib").read_text()
        want = [cond.violates(p) for p in pts]
        ys = _onnx_run(onnx_model(fns, outputs([cond]), sys_.n, "float64"), pts)
        assert [smt2_counterexample(smt, p) for p in pts] == want
        assert [vnnlib_counterexample(vnn, p, y) for p, y in zip(pts, ys)] == want
        assert 0 < sum(want) < len(pts), c  # the comparison saw both kinds of points


def _constraints(term):
    """A parsed conjunction (and ...) or single comparison -> set of (op, name, value)."""
    terms = term[1:] if term[0] == "and" else [term]
    return frozenset((t[0], t[1], float(t[2])) for t in terms)


@pytest.mark.parametrize("name", SYSTEMS)
def test_exports_at_the_authors_levels_reproduce_their_properties(reference, name, tmp_path):
    sys_, spec, _, conds = _authors(reference, name)
    export(conds, tmp_path)
    names = outputs(conds.values())
    Y = {k: f"Y_{i}" for i, k in enumerate(names)}
    for c in ("a", "c"):
        cmds = parse_sexpr((tmp_path / f"{c}.vnnlib").read_text())
        asserts = [cmd[1] for cmd in cmds if cmd[0] == "assert"]
        box = {(a[0], a[1], float(a[2])) for a in asserts if a[0] != "or" and a[1].startswith("X_")}
        assert box == {op for i, (lo, hi) in enumerate(spec["box"])
                       for op in ((">=", f"X_{i}", lo), ("<=", f"X_{i}", hi))}
        (disj,) = [a for a in asserts if a[0] == "or"]
        got = {_constraints(d) for d in disj[1:]}
        if c == "a":  # property A: W_N <= a and V_P > c2 is a counterexample
            want = {frozenset({("<=", Y["W"], spec["a"]), (">=", Y["V"], spec["c2"])})}
        else:  # property B: b <= W_N <= w2, and dW >= 0, or g >= 1, or f(x) outside X
            shell = {(">=", Y["W"], spec["b"]), ("<=", Y["W"], spec["w2"])}
            fails = [(">=", Y["dW"], 0.0)] + [(">=", Y[f"g{j}"], 1.0) for j in range(len(sys_.g))]
            fails += [op for i, (lo, hi) in enumerate(spec["box"]) for op in (("<=", Y[f"f{i}"], lo),
                                                                             (">=", Y[f"f{i}"], hi))]
            want = {frozenset(shell | {f}) for f in fails}
        assert got == want
    smt = parse_sexpr((tmp_path / "c.smt2").read_text())
    assert [cmd[1] for cmd in smt if cmd[0] == "declare-fun"] == [f"x{i}" for i in range(sys_.n)]
    assert smt[-2:] == [["check-sat"], ["exit"]]


def test_cli_export_writes_every_file_and_refuses_bad_levels(reference, tmp_path):
    spec = AUTHOR_SPECS["van_der_pol"]
    base = ["export", "van_der_pol", "--weights", reference / "van_der_pol.npz", "--c2", spec["c2"]]
    out = tmp_path / "vdp"
    r = run(*base, "--w1", spec["a"], "--w2", spec["w2"], "--out", out)
    assert r.returncode == 0, r.stderr
    files = {p.name for p in out.iterdir()}
    assert files == {"a.smt2", "b.smt2", "c.smt2", "a.vnnlib", "b.vnnlib", "c.vnnlib", "model.onnx",
                     "abcrown_a.yaml", "abcrown_b.yaml", "abcrown_c.yaml", "README.md"}
    assert "double_fp: true" in (out / "abcrown_c.yaml").read_text()  # float64 is the default
    readme = (out / "README.md").read_text()
    assert "dreal --precision" in readme and "abcrown.py" in readme and "Y_1 = W_N(x)" in readme
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    r = run(*base, "--w1", "0.5", "--w2", "0.4", "--out", out)
    assert r.returncode == 2 and "w1 < w2" in r.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing overwritten


def test_onnx_biases_are_vectors_as_auto_lirpa_needs(reference):
    _, _, fns, conds = _authors(reference, "van_der_pol")
    model = onnx_model(fns, outputs(conds.values()), 2, "float64")
    inits = {t.name: t for t in model.graph.initializer}
    made_by = {o: n for n in model.graph.node for o in n.output}
    biases = [i for n in model.graph.node if n.op_type == "Add" for i in n.input
              if i in inits and any(made_by.get(j) is not None and made_by[j].op_type == "MatMul" for j in n.input)]
    assert len(biases) == 3 * 3  # three layers, in W_N(x), and in W_N(f(x)) - W_N(x) twice
    assert all(len(inits[b].dims) == 1 for b in biases)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_abcrown_configurations_run_from_anywhere(reference, dtype, tmp_path, monkeypatch):
    import yaml

    from safedoa.exports.export import or_of_ands

    _, _, _, conds = _authors(reference, "van_der_pol")
    monkeypatch.chdir(tmp_path)
    export(conds, "out", dtype=dtype)  # a relative folder: the files still name absolute paths
    out = tmp_path / "out"
    for k, cond in conds.items():
        cfg = yaml.safe_load((out / f"abcrown_{k}.yaml").read_text())
        assert cfg["general"]["double_fp"] is (dtype == "float64")
        # (c) is an OR of ANDs (several ways to fail, each with the shell's premise); (a) is one AND
        assert cfg["general"]["enable_incomplete_verification"] is (not or_of_ands(cond))
        assert or_of_ands(cond) is (k == "c")
        for path in (cfg["model"]["onnx_path"], cfg["specification"]["vnnlib_path"]):
            assert Path(path).is_absolute() and Path(path).is_file()
    # the README's commands name files that exist, whatever the directory they run from
    readme = (out / "README.md").read_text()
    cmds = [ln.split() for ln in readme.splitlines() if ln.strip().startswith(("dreal ", "python "))]
    assert len(cmds) == 2 * len(conds)
    for cmd in cmds:
        named = [w for w in cmd if w.startswith("/")]
        assert named and all(Path(w).is_file() for w in named), cmd
    monkeypatch.chdir("/")
    assert all(Path(w).is_file() for cmd in cmds for w in cmd if w.startswith("/"))


def test_float32_export_warns_where_its_rounding_reaches_the_margins(reference, tmp_path):
    from safedoa.exports.export import float32_margins

    spec = AUTHOR_SPECS["two_machine"]
    sys_, _, fns, _ = _authors(reference, "two_machine")
    m = float32_margins(conditions(sys_, fns, spec["c2"], None, spec["w2"], eps=0.0))["s"]
    assert m["function"] == "dW" and 1e-8 < m["float32_error"] < 1e-5 < m["margin"] < 1e-2
    # with eps = that margin less 1e-7, the decrease has a margin of about 1e-7: below float32's rounding
    tight = m["margin"] - 1e-7
    assert float32_margins(conditions(sys_, fns, spec["c2"], None, spec["w2"], eps=tight))["s"]["margin"] < 2e-7
    base = ["export", "two_machine", "--weights", reference / "two_machine.npz", "--c2", spec["c2"], "--w2", spec["w2"],
            "--box=" + ",".join(str(v) for lim in spec["box"] for v in lim)]
    runs = {(eps, dtype): run(*base, "--eps", repr(eps), "--dtype", dtype, "--out", tmp_path / f"{eps}{dtype}")
            for eps in (0.0, tight) for dtype in ("float32", "float64")}
    assert all(r.returncode == 0 for r in runs.values()), [r.stderr for r in runs.values()]
    warned = {k: "warning: s: the float32 rounding error of dW" in r.stderr for k, r in runs.items()}
    assert warned == {(0.0, "float32"): False, (0.0, "float64"): False, (tight, "float32"): True, (tight, "float64"): False}


def test_unbalanced_or_unknown_input_is_refused():
    with pytest.raises(ValueError, match="unbalanced"):
        parse_sexpr("(assert (<= x0 1.0)")
    with pytest.raises(ValueError, match="no value for Y_1"):
        vnnlib_counterexample("(declare-const X_0 Real)(declare-const Y_0 Real)(declare-const Y_1 Real)", [0], [0])


# ---- the dReal backend: runs where `import dreal` works, skipped (with the reason) elsewhere --

def test_dreal_unavailable_says_why():
    if DREAL_OK:
        pytest.skip(f"dReal is installed here ({DREAL_WHY})")
    assert "import dreal failed" in DREAL_WHY and "libibex" in DREAL_WHY
    sys_ = load_system("van_der_pol")
    with pytest.raises(dreal_backend.DrealUnavailable, match="import dreal failed"):
        dreal_backend.verify_dreal(conditions(sys_, functions(sys_, _tiny_mlp(), np.eye(2), False), 1, 0.1, 0.5)["a"])


def _tiny_mlp():
    from safedoa.enclosures.network import MLP

    rng = np.random.default_rng(0)
    return MLP((rng.normal(size=(4, 2)), rng.normal(size=(1, 4))), (rng.normal(size=4), np.zeros(1)))


def test_a_delta_sat_box_beside_a_counterexample_becomes_falsified(reference):
    """dReal's delta-sat boxes often miss the counterexample by 1e-4 to 1e-2 (issue 15): the
    backend looks near the box. A fake box next to the engine's counterexample stands in
    for dReal's answer, where dReal is not installed."""
    _, _, _, conds = _authors(reference, "van_der_pol")
    cond = conds["c"]
    r = verify(cond, Budget(boxes=10_000_000))
    assert r.status == FALSIFIED
    x = np.array(r.counterexample)
    side = cond.hi - cond.lo
    lo, hi = x + 4e-3 * side, x + 5e-3 * side  # beside it, not containing it
    gen = np.random.default_rng(3)
    assert not any(cond.violates(list(p)) for p in gen.uniform(lo, hi, (200, x.size)))  # no point of the box re-checks
    p = dreal_backend.near_box(cond, lo, hi)
    assert p is not None and cond.violates(p)
    assert dreal_backend.near_box(conds["a"], lo, hi) is None  # (a) holds at the authors' levels: nothing to find


@pytest.mark.skipif(not DREAL_OK, reason=DREAL_WHY)
def test_dreal_agrees_with_the_engine_on_the_authors_network(reference):
    _, _, _, conds = _authors(reference, "van_der_pol")
    assert dreal_backend.verify_dreal(conds["a"], delta=1e-4, time_s=600).status == VERIFIED
    r = dreal_backend.verify_dreal(conds["c"], delta=1e-4, time_s=600)
    assert r.status in (FALSIFIED, "unknown")
    if r.status == FALSIFIED:
        assert conds["c"].violates(r.counterexample)
