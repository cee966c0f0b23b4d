"""The branch-and-bound engine and the quadratic certificate: known answers, soundness,
budgets, bad input, and the paper's numbers."""
import math

import numpy as np
import pytest
import sympy as sp
import torch

from safedoa import load_system
from safedoa.certificates.quadratic import c1_closed_form, c2_max, eta, quadratic_certificate, quadratic_condition
from safedoa.enclosures.bounds import SymbolicFunction
from safedoa.search.verify import (
    FALSIFIED,
    UNKNOWN,
    VERIFIED,
    Budget,
    Condition,
    Limit,
    VerificationError,
    bisection,
    level_search,
    verify,
)
from safedoa.truth.values import lyapunov_matrix

x, y = sp.symbols("x y")
S = (x, y)


def cond(premise, conclusion, box=((-1, 1), (-1, 1)), **fns):
    functions = {k: SymbolicFunction(v, S, k) for k, v in fns.items()}
    lo, hi = np.array(box, float).T
    return Condition(functions, lo, hi, premise, conclusion)


def test_interval_bounds_enclose_values():
    rng = np.random.default_rng(0)
    exprs = [x**2 * y - sp.sin(3 * x) * sp.cos(y), sp.exp(x - y) / (2 + x**2), sp.sqrt(1 + x**2) * sp.atan(y),
             (x - y) ** 3 - sp.tanh(x * y) + sp.Abs(x)]
    lo = torch.from_numpy(rng.uniform(-3, 1, size=(500, 2)))
    hi = lo + torch.from_numpy(rng.uniform(0, 2, size=(500, 2)))
    for e in exprs:
        f = SymbolicFunction(e, S)
        L, U = f.bounds(lo, hi)
        for t in np.linspace(0, 1, 7):
            for u in np.linspace(0, 1, 7):
                p = lo + (hi - lo) * torch.tensor([t, u], dtype=torch.float64)
                v = f(p)
                assert torch.all((L <= v) & (v <= U)), e


def test_true_condition_is_verified():
    r = verify(cond([], [Limit("r", hi=2.0 + 1e-6)], r=x**2 + y**2))
    assert r.status == VERIFIED and r.leaves > 0 and r.min_margin >= 0
    r = verify(cond([Limit("r", 0.5, 0.8)], [Limit("s", hi=1.3, strict=True)], r=x**2 + y**2, s=x + y))
    assert r.status == VERIFIED  # max of x + y on x^2 + y^2 <= 0.8 is sqrt(1.6) = 1.265
    lo, hi, kind = r.leaf_boxes
    assert lo.shape == hi.shape and set(np.unique(kind)) <= {0, 1}


def test_false_condition_gives_a_valid_counterexample():
    c = cond([Limit("r", 0.5, 0.8)], [Limit("s", hi=1.2, strict=True)], r=x**2 + y**2, s=x + y)
    r = verify(c)
    assert r.status == FALSIFIED
    px, py = r.counterexample
    assert 0.5 <= px**2 + py**2 <= 0.8 and px + py >= 1.2
    assert c.violates(r.counterexample)
    r = verify(Condition({"s": SymbolicFunction(sp.sin(x), (x,))}, [-3.0], [3.0], [], [Limit("s", hi=0.99)]))
    assert r.status == FALSIFIED and math.sin(r.counterexample[0]) > 0.99


def test_budget_exhaustion_gives_unknown():
    # x^2 <= 1 on [-1, 1] holds with zero margin at the ends: outward rounding never closes them
    c = Condition({"q": SymbolicFunction(x**2, (x,))}, [-1.0], [1.0], [], [Limit("q", hi=1.0)])
    r = verify(c, Budget(boxes=2000))
    assert r.status == UNKNOWN and r.open_boxes > 0 and r.reason == "box budget spent"
    r = verify(c, Budget(time_s=0.0))
    assert r.status == UNKNOWN and r.reason == "time budget spent"


def test_level_search_known_answer():
    # inf {x^2 + y^2 : x + y >= 1} = 0.5, at (0.5, 0.5)
    c = cond([], [Limit("s", hi=1.0, strict=True)], box=((-2, 2), (-2, 2)), r=x**2 + y**2, s=x + y)
    lv = level_search(c, "r", cap=8.0, rel_tol=1e-4)
    assert lv.lower <= 0.5 <= lv.upper and lv.gap <= 1e-4 * 0.5 + 1e-12
    assert c.violates(lv.counterexample)
    at = verify(c.with_premise(Limit("r", hi=lv.lower)))
    assert at.status == VERIFIED
    assert verify(c.with_premise(Limit("r", hi=lv.upper * 1.001))).status == FALSIFIED
    bis = bisection(c, "r", 0.0, 8.0, rel_tol=1e-4)
    assert bis.lower <= 0.5 <= bis.upper and bis.verifications > 5


def test_level_search_splits_where_its_level_function_is_loose():
    """inf {x (x + 1) + 1 : y > 1/2} = 3/4, at x = -1/2. The conclusion y <= 1/2 depends on y
    alone, so a split rule that looks only at the undecided limits halves y for ever and the
    lower bound of the level function over boxes as wide as X in x stays at -1; the level
    search counts fn <= its upper bound as one of those limits and closes the gap."""
    c = cond([], [Limit("h", hi=0.5)], w=x * (x + 1) + 1, h=y)
    lv = level_search(c, "w", cap=2.0, budget=Budget(boxes=20_000))
    assert lv.lower <= 0.75 <= lv.upper and lv.gap <= 1e-3 * 0.75 + 1e-12, lv.summary()
    assert lv.stats.boxes < 2_000  # measured: 189 (before the rule: the budget spent, lower -1)


def test_the_stall_rule_stops_a_level_search_and_what_it_returns_is_certified():
    """inf {x^2 + y^2 : x + y >= 1} = 0.5. With a stall window of 2000 boxes and a tolerance
    no rise can meet (1e9), the search stops at the first window, says so, and its level is
    proved by its leaves; with no stall rule the same search goes on to the optimum."""
    c = cond([], [Limit("s", hi=1.0, strict=True)], box=((-2, 2), (-2, 2)), r=x**2 + y**2, s=x + y)
    full = level_search(c, "r", cap=8.0, rel_tol=1e-6, budget=Budget(boxes=200_000))
    stalled = level_search(c, "r", cap=8.0, rel_tol=1e-6, budget=Budget(boxes=200_000, stall=2000, stall_tol=1e9))
    assert stalled.budget_spent and stalled.stop.startswith("stalled") and "2000 boxes" in stalled.stop
    assert 2000 <= stalled.stats.boxes < full.stats.boxes and stalled.lower <= full.lower <= 0.5
    assert verify(c.with_premise(Limit("r", hi=stalled.lower))).status == VERIFIED
    assert full.stop == "tolerance" and not full.budget_spent
    # a budget that asks for nothing sensible is refused
    for bad in (dict(boxes=0), dict(stall=-1), dict(stall_tol=-1.0), dict(time_s=-1.0)):
        with pytest.raises(ValueError, match="a search budget needs"):
            Budget(**bad)
    assert Budget.for_dimension(4).stall > 0 and Budget.for_dimension(2) == Budget()


def test_level_search_leaves_cover_the_box():
    c = cond([], [Limit("s", hi=1.0, strict=True)], box=((-2, 2), (-2, 2)), r=x**2 + y**2, s=x + y)
    lv = level_search(c, "r", cap=8.0, rel_tol=1e-3)
    lo, hi, kind = lv.leaf_boxes
    assert np.isclose(np.prod(hi - lo, axis=1).sum(), 16.0, rtol=1e-12)  # disjoint cover of X


@pytest.mark.parametrize("kw, message", [
    (dict(lo=[1.0, 0.0], hi=[0.0, 1.0]), "the box is empty"),
    (dict(premise=[Limit("nope", hi=1)]), "unknown function 'nope'"),
    (dict(premise=[Limit("r", hi=float("nan"))]), "NaN level"),
    (dict(lo=[float("nan"), 0.0]), "must be finite"),
    (dict(conclusion=[]), "no conclusion"),
])
def test_bad_conditions_are_refused(kw, message):
    args = dict(functions={"r": SymbolicFunction(x**2 + y**2, S)}, lo=[-1.0, -1.0], hi=[1.0, 1.0],
                premise=[], conclusion=[Limit("r", hi=3)])
    with pytest.raises(VerificationError, match=message):
        Condition(**(args | kw))


@pytest.fixture(scope="module")
def vdp_cert():
    return quadratic_certificate(load_system("van_der_pol"), confirm=True)


def test_van_der_pol_quadratic_reproduces_the_paper(vdp_cert):
    P = vdp_cert.P
    assert np.allclose([P[0, 0], P[1, 1], 2 * P[0, 1]], [16.3896, 11.4027, -11.1403], atol=1e-4)
    assert abs(vdp_cert.c2_max - 85.43) < 0.005
    # the optimum 11.1403 is set by the obstacle: min of V_P over the disc
    assert 11.1403 * (1 - 0.005) <= vdp_cert.c2 <= 11.1403
    assert vdp_cert.c2 <= vdp_cert.c2_upper <= 11.1403 * 1.001
    assert vdp_cert.status == VERIFIED and vdp_cert.c1 >= 1.78  # paper: c1 = 1.78


def test_two_machine_quadratic_reproduces_the_paper():
    cert = quadratic_certificate(load_system("two_machine"))
    P = cert.P
    assert np.allclose([P[0, 0], P[1, 1], 2 * P[0, 1]], [21.9377, 33.6321, 21.6816], atol=1e-4)
    assert 0.8592 * (1 - 0.005) <= cert.c2 <= 0.8592 and cert.c1 >= 0.21
    assert cert.status == VERIFIED


def test_certified_level_is_sound_by_sampling(vdp_cert):
    """Points with c1 <= V_P <= c2 satisfy the conclusion, by plain evaluation."""
    system = load_system("van_der_pol")
    c = quadratic_condition(system, vdp_cert.P, vdp_cert.c1, vdp_cert.eps)
    rng = np.random.default_rng(1)
    # sample the annulus in polar coordinates of the ellipse
    L = np.linalg.cholesky(np.linalg.inv(vdp_cert.P))
    theta = rng.uniform(0, 2 * np.pi, 20000)
    rad = np.sqrt(rng.uniform(vdp_cert.c1, vdp_cert.c2, 20000))
    pts = (L @ np.stack([np.cos(theta), np.sin(theta)]) * rad).T
    xt = torch.from_numpy(pts)
    assert torch.all(c.functions["dV"](xt) <= -vdp_cert.eps)
    assert torch.all(system.g_torch(xt) < 1)


def test_above_the_optimum_is_falsified_with_a_point_in_the_obstacle(vdp_cert):
    system = load_system("van_der_pol")
    c = quadratic_condition(system, vdp_cert.P, vdp_cert.c1, vdp_cert.eps)
    r = verify(c.with_premise(Limit("V", hi=11.2)))
    assert r.status == FALSIFIED and system.g_point(r.counterexample) >= 1
    p = np.array(r.counterexample)
    assert vdp_cert.c1 <= p @ vdp_cert.P @ p <= 11.2


def test_c1_closed_form_holds_by_sampling(vdp_cert):
    """V_P < c1 implies x in B and V_P(f(x)) - V_P(x) <= -eps |x|^2 (Section X-A)."""
    system = load_system("van_der_pol")
    P, R = vdp_cert.P, np.array(vdp_cert.B_radius)
    c1, a1, a2 = c1_closed_form(P, system.A, eta(system, R), R)
    assert np.isclose(c1, vdp_cert.c1)
    rng = np.random.default_rng(2)
    L = np.linalg.cholesky(np.linalg.inv(P))
    theta = rng.uniform(0, 2 * np.pi, 20000)
    rad = np.sqrt(rng.uniform(0, c1, 20000))
    pts = (L @ np.stack([np.cos(theta), np.sin(theta)]) * rad).T
    assert np.all(np.abs(pts) <= R)
    fx = system.f_torch(torch.from_numpy(pts)).numpy()
    dV = np.einsum("bi,ij,bj->b", fx, P, fx) - np.einsum("bi,ij,bj->b", pts, P, pts)
    assert np.all(dV <= -1e-3 * (pts**2).sum(1))
    assert system.g_torch(torch.from_numpy(R[None])).item() < 1  # a corner of B is safe


def test_c2_max_remark():
    P = lyapunov_matrix(load_system("van_der_pol").A)
    c = c2_max(P, np.array([-2.5, -3.5]), np.array([2.5, 3.5]))
    # the ellipse {V_P <= c} touches the box, lowered by the margin that keeps it inside in exact
    # arithmetic: its extent along x_i is sqrt(c (P^-1)_ii)
    from safedoa.certificates.quadratic import C2_MAX_MARGIN

    ext = np.sqrt(c * np.diag(np.linalg.inv(P)))
    assert 0 < min(2.5 - ext[0], 3.5 - ext[1]) < 3.5 * C2_MAX_MARGIN


def test_gradient_ascent_finds_a_counterexample_that_sampling_misses():
    # a bump of height 1.5 at (0.37, -0.23): "bump <= 1" fails only within 0.02 of its centre
    bump = 1.5 * sp.exp(-((x - 0.37) ** 2 + (y + 0.23) ** 2) / 0.001)
    c = cond([], [Limit("b", hi=1.0)], b=bump)
    with_ascent = verify(c, Budget(boxes=8, batch=4))
    assert with_ascent.status == FALSIFIED and c.violates(with_ascent.counterexample)
    assert verify(c, Budget(boxes=8, batch=4, ascent=0)).status == UNKNOWN  # sampling alone: not yet


def test_cuda_is_refused_clearly_without_a_gpu_and_agrees_with_the_cpu_with_one():
    c = cond([Limit("r", 0.5, 0.8)], [Limit("s", hi=1.3, strict=True)], r=x**2 + y**2, s=x + y)
    if not torch.cuda.is_available():
        with pytest.raises(VerificationError, match="no CUDA device"):
            verify(c, Budget(device="cuda"))
        pytest.skip("no CUDA device here: the agreement with the CPU is checked where there is one")
    cpu, gpu = verify(c), verify(c, Budget(device="cuda"))
    assert cpu.status == gpu.status == VERIFIED and gpu.leaf_boxes[0].shape[1] == 2
    lv = level_search(cond([], [Limit("s", hi=1.3)], r=x**2 + y**2, s=x + y), "r", cap=2.0, budget=Budget(device="cuda"))
    assert lv.lower == pytest.approx(0.845, rel=2e-3)  # (1.3 / sqrt 2)^2


def test_chapter_8_searches_give_the_same_numbers_with_a_clock_1000_times_fast(reference, monkeypatch):
    """What the book prints is bounded by counts, never by the clock: chapter 8's searches
    (the 4-D quadratic level, the shell level of W_N, here on the authors' network, with
    smaller box budgets) give the same numbers when time.perf_counter runs 1000 times fast
    (a machine 1000 times busier), where any limit in seconds would stop them early."""
    import time

    from safedoa.certificates.certificate import find_shell_level
    from safedoa.enclosures.network import load_model

    sys_ = load_system("power_4d")
    mlp = load_model(reference / "power_4d.npz", 4)

    def searches():
        q = quadratic_certificate(sys_, budget=Budget(boxes=5_000))
        s = find_shell_level(sys_, mlp, q.P, q.c2, tol=0.01, budget=Budget(boxes=2_500))
        return q.c2, q.c2_upper, s.w2, s.search.summary()["boxes"]

    real = searches()
    start, clock = time.perf_counter(), time.perf_counter
    monkeypatch.setattr(time, "perf_counter", lambda: start + 1000 * (clock() - start))
    assert searches() == real


def test_a_level_search_takes_the_tight_bound_of_its_key_when_the_policy_has_stopped_them(reference):
    """A level search orders its boxes by the lower bound of its level function, and the
    smallest one is the level it certifies, so `_assess` takes that function's tight bound
    (CROWN for W_N) on every undecided box even once the policy has stopped tight bounds for
    the rest; without a key it keeps the interval bound then (the 3-D map's certified level
    stayed at -3 while its counterexamples lay at 0.73)."""
    from safedoa.certificates.certificate import condition_s, functions
    from safedoa.enclosures.network import load_model
    from safedoa.search.verify import _assess

    vdp = load_system("van_der_pol")
    mlp = load_model(reference / "van_der_pol.npz", 2)
    q = quadratic_certificate(vdp, budget=Budget(boxes=5_000))
    cond = condition_s(vdp, functions(vdp, mlp, q.P, crown=True), q.c2).with_premise(Limit("W"))
    rng = np.random.default_rng(0)
    lo = torch.from_numpy(vdp.lo + (vdp.hi - vdp.lo) * rng.random((200, 2)) * 0.9)
    hi = lo + torch.from_numpy((vdp.hi - vdp.lo) * 0.1)
    scale = torch.from_numpy(vdp.hi - vdp.lo)

    class Stopped:
        def use(self):
            return False

    loose = _assess(cond, lo, hi, scale, Stopped())[0]["W"][0]
    keyed = _assess(cond, lo, hi, scale, Stopped(), key=("W", math.inf))[0]["W"][0]
    assert torch.all(keyed >= loose)
    assert float((keyed - loose).max()) > 0.05, "the tight bound must improve some boxes' keys"
    # the key's bound is the interval and tight bounds intersected: sound on sampled points
    pts = lo + (hi - lo) * torch.rand(lo.shape, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    assert torch.all(cond.functions["W"](pts) >= keyed - 1e-9)
