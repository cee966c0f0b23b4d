"""Neural certificates (Section X-B): bounds, known answers, the authors' networks, end to end."""
import dataclasses
import json

import numpy as np
import pytest
import torch
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa.certificates.certificate import check_levels, conclusion_c, find_levels, functions
from safedoa.check import check_certificate
from safedoa.enclosures.netbounds import NetworkFunction
from safedoa.enclosures.network import MLP, load_model
from safedoa.problem.systems import load_system
from safedoa.reports.paper import AUTHOR_SPECS
from safedoa.search.verify import FALSIFIED, UNKNOWN, VERIFIED, Budget, Condition, Limit, verify
from safedoa.truth.values import ValueFunctions, lyapunov_matrix

VDP = load_system("van_der_pol")


def random_mlp(n=2, hidden=(12, 9), seed=0):
    rng = np.random.default_rng(seed)
    sizes = (n, *hidden, 1)
    return MLP(tuple(rng.normal(size=(sizes[i + 1], sizes[i])) for i in range(len(sizes) - 1)),
               tuple(rng.normal(size=sizes[i + 1]) * 0.3 for i in range(len(sizes) - 1)))


@pytest.mark.parametrize("kind", ["W", "Wf", "dW"])
@pytest.mark.parametrize("tight,crown", [(False, True), (True, True), (True, "bound-propagation")])
def test_network_bounds_enclose_sampled_values(kind, tight, crown):
    fn = NetworkFunction(random_mlp(), kind, VDP.states, VDP.f, crown=crown)
    gen = torch.Generator().manual_seed(1)
    for radius in (0.5, 0.05, 0.002):
        c = (torch.rand(300, 2, generator=gen, dtype=torch.float64) - 0.5) * 4
        lo, hi = c - radius, c + radius
        L, U, _ = fn.bounds_and_widths(lo, hi, tight)
        for _ in range(5):
            x = lo + (hi - lo) * torch.rand(lo.shape, generator=gen, dtype=torch.float64)
            v = fn(x)
            assert bool(((L <= v) & (v <= U)).all())
        corners = torch.stack([lo, hi])  # the box's own corners too
        assert bool(((L <= fn(corners[0])) & (fn(corners[1]) <= U)).all())
        assert float(fn.point(c[0].tolist())) == pytest.approx(float(fn(c[:1])[0]), abs=1e-12)


def test_our_crown_is_sound_and_as_tight_as_interval_bounds():
    """crown_tanh against sampled values (and the tanh relaxation against tanh itself), on a
    deeper random network and wide boxes, where its relaxations matter."""
    from safedoa.enclosures.netbounds import _tanh_relaxation, _Tensors, crown_tanh, network_interval

    gen = torch.Generator().manual_seed(3)
    l = (torch.rand(2000, generator=gen, dtype=torch.float64) - 0.5) * 8
    u = l + torch.rand(2000, generator=gen, dtype=torch.float64) ** 3 * 4
    a, cl, cu = _tanh_relaxation(l, u)
    z = l[:, None] + (u - l)[:, None] * torch.linspace(0, 1, 201, dtype=torch.float64)
    gap = torch.tanh(z) - a[:, None] * z
    assert bool((gap >= cl[:, None]).all() and (gap <= cu[:, None]).all())
    mlp = random_mlp(n=3, hidden=(20, 15, 10), seed=4)
    T = _Tensors.of(mlp)
    for radius in (1.0, 0.1, 0.01):
        c = (torch.rand(500, 3, generator=gen, dtype=torch.float64) - 0.5) * 4
        lo, hi = c - radius, c + radius
        L, U = crown_tanh(T, lo, hi, chunk=128)
        IL, IU, _, _ = network_interval(T, lo, hi, gradient=False)
        assert bool((L >= IL).all() and (U <= IU).all())  # intersected with the interval bounds
        x = lo[:, None] + (hi - lo)[:, None] * torch.rand(500, 40, 3, generator=gen, dtype=torch.float64)
        v = mlp(x.reshape(-1, 3)).reshape(500, 40)
        assert bool((v >= L[:, None]).all() and (v <= U[:, None]).all())
        if radius == 0.01:  # linear bounds win on small boxes
            assert float((U - L).mean()) < 0.5 * float((IU - IL).mean())


def test_network_derivatives_and_segment_gradient_enclose_autograd():
    """Forward-mode interval gradient and Hessian of W_N, and the gradient of
    W_N(f(x)) - W_N(x) from the Hessian on the segment [x, f(x)], against autograd at
    sampled points; on small boxes of the 4-D system the segment form is much narrower than
    the first-order one (the gradients of the two terms alone), which is why it exists."""
    from safedoa.enclosures.bounds import interval_extension
    from safedoa.enclosures.netbounds import (
        _Tensors,
        crown_tanh,
        network_derivatives,
        network_interval,
        segment_gradient,
    )

    gen = torch.Generator().manual_seed(5)
    mlp = random_mlp(n=3, hidden=(20, 15, 10), seed=6)
    T = _Tensors.of(mlp)
    c = (torch.rand(200, 3, generator=gen, dtype=torch.float64) - 0.5) * 4
    lo, hi = c - 0.2, c + 0.2
    gc, gr, Hc, Hr = network_derivatives(T, lo, hi, crown_tanh(T, lo, hi, preactivations=True)[2])
    x = lo + (hi - lo) * torch.rand(lo.shape, generator=gen, dtype=torch.float64)
    for i in range(0, 200, 20):
        g = torch.autograd.functional.jacobian(lambda y: mlp(y[None])[0], x[i])
        H = torch.autograd.functional.hessian(lambda y: mlp(y[None])[0], x[i])
        assert bool(((g - gc[i]).abs() <= gr[i]).all() and ((H - Hc[i]).abs() <= Hr[i]).all())
    system = load_system("power_4d")
    mlp = random_mlp(n=4, hidden=(50, 50), seed=7)
    mlp = MLP(tuple(W * 0.3 for W in mlp.weights), mlp.biases)
    fn = NetworkFunction(mlp, "dW", system.states, system.f)
    T = _Tensors.of(mlp)
    c = (torch.rand(300, 4, generator=gen, dtype=torch.float64) - 0.5) * 4
    lo, hi = c - 0.025, c + 0.025
    yl, yh = fn._f_box(lo, hi)
    d = [interval_extension(e, system.states, lo, hi) for e in fn._d]
    Dd = [interval_extension(list(row), system.states, lo, hi) for row in fn._Dd]
    sl, sh = segment_gradient(T, lo, hi, yl, yh, d, Dd, chunk=128)
    x = (lo + (hi - lo) * torch.rand(lo.shape, generator=gen, dtype=torch.float64)).requires_grad_(True)
    (g,) = torch.autograd.grad(fn(x).sum(), x)
    assert bool(((sl <= g) & (g <= sh)).all())
    _, _, yg_lo, yg_hi = network_interval(T, yl, yh)  # first order: grad W_N(Y) Df(B) - grad W_N(B)
    _, _, xg_lo, xg_hi = network_interval(T, lo, hi)
    first = (yg_hi - yg_lo).sum(1) + (xg_hi - xg_lo).sum(1)  # a lower bound of its width
    assert float((sh - sl).sum(1).median()) < 0.25 * float(first.median())


def test_known_answers_for_network_conditions():
    mlp = random_mlp()
    fn = {"W": NetworkFunction(mlp, "W", VDP.states)}
    lo, hi = VDP.lo, VDP.hi
    top = float(np.abs(mlp.weights[-1]).sum() + abs(mlp.biases[-1][0]))  # |W_N| <= this
    ok = verify(Condition(fn, lo, hi, [], [Limit("W", hi=top + 1e-9)], name="true"))
    assert ok.status == VERIFIED and ok.leaves >= 1
    w0 = mlp.point([0.0, 0.0])
    bad = Condition(fn, lo, hi, [], [Limit("W", lo=w0 + 0.01)], name="false at 0")
    r = verify(bad)
    assert r.status == FALSIFIED and bad.violates(r.counterexample)
    assert mlp.point(r.counterexample) < w0 + 0.01
    true = Condition(fn, lo, hi, [], [Limit("W", hi=top + 1e-9)], name="true, no time")
    u = verify(true, Budget(time_s=0.0))
    assert u.status == UNKNOWN and u.open_boxes == 1 and "time budget" in u.reason


def _spec(name):
    sys_ = dataclasses.replace(load_system(name), domain=AUTHOR_SPECS[name]["box"])
    return sys_, AUTHOR_SPECS[name]


@pytest.mark.parametrize("name,expect", [("van_der_pol", {"a": VERIFIED, "b": FALSIFIED, "c": FALSIFIED}),
                                         ("two_machine", {"a": VERIFIED, "b": FALSIFIED, "c": FALSIFIED})])
def test_authors_networks_at_their_levels(reference, name, expect):
    sys_, spec = _spec(name)
    path = reference / f"{name}.npz"
    mlp, P = load_model(path, sys_.n), np.load(path)["P"]
    res = check_levels(sys_, mlp, P, spec["c2"], spec["a"], spec["w2"], eps=0.0, shell_from=spec["b"],
                       budget=Budget(boxes=10_000_000))
    assert {k: r.status for k, r in res.items()} == expect
    V = lambda x: float(np.asarray(x) @ P @ np.asarray(x))  # noqa: E731
    xb = res["b"].counterexample  # V_P <= c2 but W_N > w2, by plain evaluation
    assert V(xb) <= spec["c2"] and mlp.point(xb) > spec["w2"]
    xc = res["c"].counterexample  # in the shell, and no strict decrease (or unsafe, or f leaves X)
    fx = sys_.evaluate_point(xc)
    assert spec["b"] <= mlp.point(xc) <= spec["w2"]
    assert (mlp.point(fx) - mlp.point(xc) >= 0) or sys_.g_point(xc) >= 1 or not np.all((sys_.lo <= fx) & (fx <= sys_.hi))


def test_authors_4d_network_fails_the_decrease(reference):
    sys_, spec = _spec("power_4d")
    path = reference / "power_4d.npz"
    mlp, P = load_model(path, 4), np.load(path)["P"]
    fns = functions(sys_, mlp, P)
    from safedoa.certificates.certificate import condition_c
    r = verify(condition_c(sys_, fns, spec["b"], spec["w2"], eps=0.0), Budget(boxes=10_000_000))
    assert r.status == FALSIFIED
    x = r.counterexample
    assert mlp.point(sys_.evaluate_point(x)) - mlp.point(x) >= 0


@pytest.fixture(scope="module")
def vdp_certificate(vdp_certificates, vdp_model):
    """Chapter 6's paper-form certificate of the quick Van der Pol network."""
    cert, path = vdp_certificates["paper"]
    return path, cert, vdp_model[0]


def test_a_certificate_is_reused_only_when_made_the_same_way(vdp_certificate, vdp_model, tmp_path, monkeypatch):
    """`certified` reads a certificate back only where this model file, these options and
    this code made it; anything else is computed again."""
    import safedoa.base.fileio
    import safedoa.certificates.pipeline as C

    path, cert, mlp = vdp_certificate
    model = vdp_model[1]
    monkeypatch.setattr(C, "certify", lambda *a, **k: pytest.fail("computed again"))
    again, where = C.certified(path, VDP, mlp, model, grid=201, form="paper")
    assert where == path and again == json.loads(path.read_text())
    assert C.reusable(path, VDP, model, grid=101, form="paper") is None  # other options
    assert C.reusable(path, VDP, model, grid=201) is None  # the other form
    assert C.reusable(path, VDP, model, grid=201, form="paper", budget=Budget(boxes=1000)) is None
    other = tmp_path / "other.npz"
    MLP(mlp.weights, tuple(b + 1e-9 for b in mlp.biases), metadata=mlp.metadata).save(other)
    assert C.reusable(path, VDP, other, grid=201, form="paper") is None  # another network
    (tmp_path / "bad.json").write_text("{not json")
    assert C.reusable(tmp_path / "bad.json", VDP, model, grid=201, form="paper") is None
    monkeypatch.setattr(safedoa.base.fileio, "code_version", lambda notebooks=False: "changed")
    monkeypatch.setattr(C, "code_version", safedoa.base.fileio.code_version)
    assert C.reusable(path, VDP, model, grid=201, form="paper") is None  # other code


def test_a_certificate_without_a_network_or_without_its_candidate_is_reused_and_says_so(tmp_path, monkeypatch):
    """A certificate made without the system's Lyapunov candidate records that in its request
    (so a rerun reads it back, and one with the candidate does not), as does one made without
    a network; Theta a point is read back as the nominal system it is certified as."""
    import sympy as sp

    import safedoa.certificates.pipeline as C
    from safedoa import System
    from safedoa.problem.systems import van_der_pol_mu

    x1, x2 = sp.symbols("x1 x2")
    pend = System("pend", (x1, x2), [x1 + sp.Float(0.05) * x2, x2 + sp.Float(0.05) * (-sp.sin(x1) - x2 / 2)],
                  [(-2, 2), (-2, 2)], dt=0.05, lyapunov=1 - sp.cos(x1) + x2**2 / 2)
    cert, path = C.certified(tmp_path / "c.json", pend, None, None, grid=21, lyapunov=False)
    assert cert["request"]["lyapunov"] is None and "lyapunov" not in cert and cert["model_file"] is None
    point, point_path = C.certified(tmp_path / "p.json", van_der_pol_mu(0.0), None, None, grid=21)
    monkeypatch.setattr(C, "certify", lambda *a, **k: pytest.fail("computed again"))
    assert C.certified(path, pend, None, None, grid=21, lyapunov=False)[0] == json.loads(path.read_text())
    assert C.reusable(path, pend, None, grid=21) is None  # with the candidate: another request
    assert C.certified(point_path, van_der_pol_mu(0.0), None, None, grid=21)[0] == json.loads(point_path.read_text())


def test_certified_roa_is_safe_and_attractive(vdp_certificate):
    path, cert, mlp = vdp_certificate
    assert cert["verified"], cert.get("reason")
    assert all(c["status"] == VERIFIED for c in cert["conditions"].values())
    assert cert["w1"] < cert["w2"] and 0 < cert["c2"] <= cert["c2_quadratic"] + 1e-12
    # sample the certified ROA and simulate: every point stays safe and converges
    gen = torch.Generator().manual_seed(0)
    lo, hi = torch.from_numpy(VDP.lo), torch.from_numpy(VDP.hi)
    x = lo + (hi - lo) * torch.rand(40000, 2, generator=gen, dtype=torch.float64)
    x = x[mlp(x) <= cert["w2"]][:5000]
    assert len(x) > 1000
    assert bool(ValueFunctions(VDP).simulate(x).in_doa.all())
    a = cert["areas"]
    assert a["neural_outside_doa"] == 0 and a["neural_coverage"] > a["quadratic_coverage"]
    # the refinement rounds of training carry the quick network past 45% (40% without them)
    assert a["neural_coverage"] > 0.45, a
    # w2 is set by a genuine counterexample of (c) just above it, re-checked by plain evaluation
    p = conclusion_c(VDP, mlp, cert["levels"]["searches"]["c"]["counterexample"])
    assert cert["w2"] <= p["W"] <= cert["w2"] + 2e-3
    assert p["dW"] > -cert["eps"] or p["g"] >= 1 or not p["f_in_X"], p


def test_levels_out_of_time_keep_the_round_they_were_found_in(vdp_certificate):
    """With no time left after the first round, find_levels returns that round's levels at
    that round's c2 (where (b) fails: not valid), never its w1 with a lowered c2."""
    _, cert, mlp = vdp_certificate
    assert len(cert["levels"]["rounds"]) == 2  # this network needs c2 lowered once
    P = np.array(cert["P"])
    lv = find_levels(VDP, mlp, P, cert["c2_quadratic"], cert["c1"], time_s=0.0)
    assert len(lv.rounds) == 1 and lv.c2 == cert["c2_quadratic"] and lv.c2 > lv.c2_b and not lv.valid
    assert lv.w1 == pytest.approx(lv.rounds[0]["w1"])


def test_why_no_levels_names_the_budget_or_the_counterexample():
    """The reason certify gives: a (c) search stopped by its budget is said to be so (even with
    a counterexample far above w1), a converged one that fails just above w1 names its
    counterexample."""
    from safedoa.certificates.certificate import NeuralLevels
    from safedoa.certificates.pipeline import _why_not
    from safedoa.search.verify import LevelResult, Stats

    def levels(c):
        a = LevelResult("W", 0.2, 0.2005, [0.0], False, Stats())
        return NeuralLevels(140.0, 0.2, c.lower, 1e-6, 95.0, searches={"a": a, "c": c})

    spent = LevelResult("W", 0.1925, 0.63, [1.0, 2.0], False, Stats(), budget_spent=True)
    assert "stopped at its budget" in _why_not(levels(spent))
    fails = LevelResult("W", 0.2, 0.2004, [1.0, 2.0], False, Stats())
    assert "fails just above w1" in _why_not(levels(fails)) and "[1.0, 2.0]" in _why_not(levels(fails))


def test_check_accepts_and_rejects_tampering(vdp_certificate, tmp_path):
    path, _, _ = vdp_certificate
    cert = json.loads(path.read_text())  # as written, with the hashes
    assert check_certificate(path)["valid"]
    raised = dict(cert, w2=cert["w2"] + 0.05)  # a tampered level
    model_beside(path, tmp_path)
    (tmp_path / "l.leaves.npz").write_bytes(path.with_name(cert_leaves(path)).read_bytes())
    (tmp_path / "l.json").write_text(json.dumps(dict(raised, leaves_file="l.leaves.npz")))
    report = check_certificate(tmp_path / "l.json")
    assert not report["valid"] and not report["conditions"]["c"]["ok"]
    data = dict(np.load(path.with_name(cert_leaves(path))))  # a tampered leaf, hash updated
    data["c_hi"] = data["c_hi"].copy()
    data["c_hi"][0, 0] = (data["c_lo"][0, 0] + data["c_hi"][0, 0]) / 2
    np.savez(tmp_path / "t.leaves.npz", **data)
    from safedoa.check import sha256
    (tmp_path / "t.json").write_text(json.dumps(dict(cert, leaves_file="t.leaves.npz",
                                                     leaves_sha256=sha256(tmp_path / "t.leaves.npz"))))
    report = check_certificate(tmp_path / "t.json")
    assert not report["valid"] and "reason" in report["conditions"]["c"]
    (tmp_path / "h.json").write_text(json.dumps(dict(cert, leaves_file="t.leaves.npz")))  # stale hash
    assert "does not match" in check_certificate(tmp_path / "h.json")["reason"]


def test_partition_error_names_gaps_overlaps_and_boxes_that_are_no_bisection():
    """check's partition test (all nodes of a level at once) accepts the leaves of a bisection
    of X, in any order, and names what is wrong with leaves that are not one."""
    from safedoa.check import partition_error

    root_lo, root_hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 4.0, 3.0])
    boxes, rng = [(root_lo, root_hi)], np.random.default_rng(0)
    for _ in range(60):  # bisect random leaves along random coordinates
        lo, hi = boxes.pop(int(rng.integers(len(boxes))))
        d, mid = int(rng.integers(3)), (lo + hi) / 2
        h1, l2 = hi.copy(), lo.copy()
        h1[d] = l2[d] = mid[d]
        boxes += [(lo, h1), (l2, hi)]
    lo, hi = np.array([b[0] for b in boxes]), np.array([b[1] for b in boxes])
    order = rng.permutation(len(lo))
    assert partition_error(lo[order], hi[order], root_lo, root_hi) is None
    assert "no leaf covers" in partition_error(lo[1:], hi[1:], root_lo, root_hi)
    assert "overlap" in partition_error(np.vstack([lo, lo[:1]]), np.vstack([hi, hi[:1]]), root_lo, root_hi)
    thirds = np.array([[-1.0, 0, 2], [-1 / 3, 0, 2]]), np.array([[-1 / 3, 4, 3], [1.0, 4, 3]])
    assert "not a bisection" in partition_error(*thirds, root_lo, root_hi)
    assert "outside X" in partition_error(lo - 1, hi, root_lo, root_hi)
    assert partition_error(root_lo[None], root_hi[None], root_lo, root_hi) is None


def test_the_shell_form_is_verified_by_the_leaves_of_its_level_search(vdp_certificates, vdp_model):
    """certify keeps the shell form's level search's leaves as its verification (they prove
    (s) at the level it returns); a verification from scratch at that level agrees, and check
    accepts the leaves."""
    from safedoa.check import kept_check

    cert, path = vdp_certificates["shell"]
    s = cert["conditions"]["s"]
    assert s["status"] == VERIFIED and s["leaves"] == cert["levels"]["searches"]["s"]["leaves"] > 0
    fresh = check_levels(VDP, vdp_model[0], np.array(cert["P"]), cert["c2"], None, cert["w2"], eps=cert["eps"])
    assert fresh["s"].status == VERIFIED
    assert kept_check(path)["conditions"]["s"]["ok"]


def test_a_kept_check_is_read_back_only_while_its_files_are_the_same(vdp_certificate, tmp_path, monkeypatch):
    import safedoa.check.verdict as check

    path, _, _ = vdp_certificate
    cert = json.loads(path.read_text())
    model_beside(path, tmp_path)
    (tmp_path / "k.leaves.npz").write_bytes(path.with_name(cert_leaves(path)).read_bytes())
    (tmp_path / "k.json").write_text(json.dumps(dict(cert, leaves_file="k.leaves.npz")))
    first = check.kept_check(tmp_path / "k.json")
    untimed = lambda report: {k: v for k, v in report.items() if k != "times"}  # noqa: E731  (seconds differ)
    assert untimed(first) == untimed(json.loads(json.dumps(check_certificate(tmp_path / "k.json")))) and first["valid"]
    assert (tmp_path / "k.check.json").is_file()
    real = check.check_certificate
    monkeypatch.setattr(check, "check_certificate", lambda *a: pytest.fail("checked again"))
    assert check.kept_check(tmp_path / "k.json") == first  # the same files: read back
    monkeypatch.setattr(check, "check_certificate", real)
    data = dict(np.load(tmp_path / "k.leaves.npz"))  # a leaf file changed: checked again, and refused
    data["c_hi"] = data["c_hi"].copy()
    data["c_hi"][0, 0] = (data["c_lo"][0, 0] + data["c_hi"][0, 0]) / 2
    np.savez(tmp_path / "k.leaves.npz", **data)
    assert not check.kept_check(tmp_path / "k.json")["valid"]
    # a certificate that claims nothing (no levels verified, no growth, no leaves) is kept too
    claims_nothing = {k: v for k, v in cert.items() if k not in ("growth", "lyapunov")} | {"verified": False}
    (tmp_path / "n.json").write_text(json.dumps(claims_nothing))
    assert untimed(check.kept_check(tmp_path / "n.json")) == untimed(check_certificate(tmp_path / "n.json"))
    assert not check.kept_check(tmp_path / "n.json")["valid"]


def cert_leaves(path):
    return json.loads(path.read_text())["leaves_file"]


def model_beside(path, folder):
    """The certificate's model copied into `folder`, under the name the certificate records:
    a copy of its JSON there finds it (a certificate's files lie in its folder)."""
    name = json.loads(path.read_text())["model_file"]
    (folder / name).write_bytes((path.parent / name).read_bytes())


def test_cli_verify_and_levels_on_the_authors_network(reference):
    spec = AUTHOR_SPECS["van_der_pol"]
    out = run("verify", "van_der_pol", "--weights", str(reference / "van_der_pol.npz"), "--c2", str(spec["c2"]),
              "--w1", str(spec["a"]), "--w2", str(spec["w2"]), "--json")
    assert out.returncode == 1, out.stderr  # not all three hold
    res = json.loads(out.stdout)
    assert res["conditions"]["a"]["status"] == VERIFIED and res["conditions"]["b"]["status"] == FALSIFIED
    assert len(res["conditions"]["b"]["counterexample"]) == 2 and res["time_s"] > 0
    out = run("levels", "van_der_pol", "--weights", str(reference / "van_der_pol.npz"), "--c2", str(spec["c2"]),
              "--form", "paper", "--json")
    assert out.returncode == 0, out.stderr
    lv = json.loads(out.stdout)
    assert lv["valid"] and lv["w1"] < lv["w2"] and lv["c2"] <= spec["c2"]
    # the printed levels verify from scratch
    again = run("verify", "van_der_pol", "--weights", str(reference / "van_der_pol.npz"), "--c2", repr(lv["c2"]),
                "--w1", repr(lv["w1"]), "--w2", repr(lv["w2"]), "--json")
    assert again.returncode == 0 and all(c["status"] == VERIFIED for c in json.loads(again.stdout)["conditions"].values())


def test_cli_certify_a_user_system(user_system_file, tmp_path):
    model = tmp_path / "mine.npz"
    out = run("train", f"{user_system_file}:mine", "--out", str(model), "--set", "collocation=20000",
              "--set", "epochs=8", "--set", "data=500", "--set", "guided_rounds=0")
    assert out.returncode == 0, out.stderr
    out = run("certify", f"{user_system_file}:mine", "--model", str(model), "--out", str(tmp_path / "c.json"),
              "--cells", "40000", "--json")
    assert out.returncode in (0, 1), out.stderr
    cert = json.loads((tmp_path / "c.json").read_text())
    assert cert["system"] == "mine" and cert["c2_quadratic"] > 0 and "areas" in cert
    if cert["verified"]:
        assert run("check", str(tmp_path / "c.json")).returncode == 0
    fig = tmp_path / "c.png"
    assert run("plot", str(tmp_path / "c.json"), "--out", str(fig), "--grid", "61").returncode == 0 and fig.stat().st_size > 10000


def test_bad_levels_and_files_are_refused(tmp_path):
    P = lyapunov_matrix(VDP.A)
    with pytest.raises(ValueError, match="w1 < w2"):
        check_levels(VDP, random_mlp(), P, 1.0, 0.5, 0.2)
    out = run("verify", "van_der_pol", "--weights", str(tmp_path / "none.npz"), "--c2", "1", "--w1", "0.1", "--w2", "0.2")
    assert out.returncode == 2 and "does not exist" in out.stderr
    out = run("check", str(tmp_path / "none.json"))
    assert out.returncode == 2 and "does not exist" in out.stderr


def test_the_cache_replaces_a_certificate_of_older_code_and_keeps_another_beside_it(tmp_path):
    """A certificate file made by another version of the code is stale: the book's cache makes
    it again under its own name, where one made otherwise by this code (another chapter's) is
    kept and the new one goes beside it."""
    import safedoa

    cache = safedoa.Cache(tmp_path, "quick")
    cert, path = cache.certificate(VDP, None, None, grid=41)  # no network: the quadratic core alone
    data = json.loads(path.read_text())
    data["request"]["code"] = "an-older-version"
    path.write_text(json.dumps(data))
    again, where = cache.certificate(VDP, None, None, grid=41)
    assert where == path and json.loads(path.read_text())["request"]["code"] != "an-older-version"
    other, beside = cache.certificate(VDP, None, None, grid=51)
    assert beside != path and beside.parent == path.parent and json.loads(path.read_text())["request"]["grid"] == 41
