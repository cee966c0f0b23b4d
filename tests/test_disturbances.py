"""Systems with disturbances, x+ = f(x, theta) with theta in a box Theta free at every step
(safedoa/problem/systems.py), and the outer estimate of their robust safe DOA by adversaries
(safedoa/truth/robust.py): bad declarations refused in one line, Theta a point is the nominal
system, and known answers of a switched linear map."""
import numpy as np
import pytest
import sympy as sp
import torch
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa import System
from safedoa.problem.systems import InvalidSystem, load_system
from safedoa.truth.robust import adversaries, counterexample, outer_estimate
from safedoa.truth.values import lyapunov_matrix

x1, x2, mu, nu = sp.symbols("x1 x2 mu nu")
DT = sp.Float(0.1)
F_VDP = [x1 - DT * x2, x2 + DT * (x1 + mu * (x1**2 - 1) * x2)]

VDP_MU = '''import sympy as sp
from safedoa import System

x1, x2, mu = sp.symbols("x1 x2 mu")
dt = sp.Float(0.1)
vdp_mu = System("vdp_mu", (x1, x2), [x1 - dt * x2, x2 + dt * (x1 + mu * (x1**2 - 1) * x2)],
                [(-3, 3), (-3, 3)], dt=0.1, disturbances={mu: (0.8, 1.2)})
'''


def vdp_mu(**changes):
    kw = dict(name="vdp_mu", states=(x1, x2), f=F_VDP, domain=load_system("van_der_pol").domain, dt=0.1,
              g=[1 + sp.Rational(1, 4) - ((x1 - 1) ** 2 + (x2 - 1) ** 2) / sp.Rational(1, 4)],
              disturbances={mu: (0.8, 1.2)})
    return System(**(kw | changes))


@pytest.mark.parametrize("change,message", [
    ({"disturbances": {mu: (1.2, 0.8)}}, "the disturbance mu has an empty interval [1.2, 0.8] (lo > hi)"),
    ({"disturbances": {x1: (0, 1)}}, "the disturbance x1 is also a state"),
    ({"f": [F_VDP[0] + (mu - 1) / 100, F_VDP[1]]}, "at mu = 0.8: the origin is not an equilibrium"),
    ({"disturbances": {mu: (-30, 1)}}, "at mu = -30: the linearisation A = Df(0) is not Schur"),
    ({"g": [mu * x1**2]}, "g[0] uses the disturbance ['mu']"),
    ({"f": [F_VDP[0] + nu * x1 / 100, F_VDP[1]]}, "f[0] uses symbols ['nu'] that are not states"),
    ({"disturbances": {mu: (0.8, float("nan"))}}, "disturbance mu hi must be finite"),
])
def test_bad_disturbances_are_refused_in_one_line_naming_them(change, message):
    with pytest.raises(InvalidSystem) as exc:
        vdp_mu(**change)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_a_system_with_disturbances_needs_a_theta_and_theta_a_point_is_the_nominal_system():
    s = vdp_mu()
    assert s.theta == (mu,) and s.Theta[0].tolist() == [0.8] and s.Theta[1].tolist() == [1.2]
    with pytest.raises(InvalidSystem, match=r"disturbances \(mu in \[0.8, 1.2\]\): f\(x\) needs a value"):
        s.f_torch(torch.zeros(1, 2, dtype=torch.float64))
    nominal, vdp = s.nominal(), load_system("van_der_pol")
    assert not nominal.disturbances
    assert nominal.f == vdp.f  # the same expressions: mu = 1 substituted as the integer 1
    x = torch.rand(50, 2, dtype=torch.float64) * 6 - 3
    assert torch.equal(s.f_theta_torch(x, torch.ones(50, 1, dtype=torch.float64)), vdp.f_torch(x))
    with pytest.raises(InvalidSystem, match=r"unknown disturbance \['nu'\]"):
        s.with_disturbances({"nu": (0, 1)})
    assert s.with_disturbances({"mu": (0.9, 1.1)}).Theta[1].tolist() == [1.1]


def test_the_command_line_refuses_bad_disturbances_and_the_paper_form_with_them(tmp_path):
    """Every command takes a system with disturbances; a malformed, empty or unknown
    --disturbance and the paper form (a)-(c) with disturbances are refused in one line,
    before any work and without writing anything."""
    (tmp_path / "vdp_mu.py").write_text(VDP_MU)
    spec = f"{tmp_path / 'vdp_mu.py'}:vdp_mu"
    for bad, said in (("mu=1.2:0.8", "is empty (LO > HI)"), ("mu", "expected NAME=LO:HI"),
                      ("nu=1", "unknown disturbance ['nu']")):
        for cmd in (("certify", spec, "--out", tmp_path / "c.json"), ("train", spec, "--out", tmp_path / "m.npz")):
            out = run(*cmd, "--disturbance", bad)
            assert out.returncode == 2 and said in out.stderr, out.stderr
    for cmd in (("certify", spec, "--form", "paper", "--out", tmp_path / "c.json"),
                ("levels", spec, "--form", "paper", "--weights", tmp_path / "none.npz")):
        out = run(*cmd)
        assert out.returncode == 2 and r"shell form (s) only" in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.glob("c.*")) and not (tmp_path / "m.npz").exists()


def switched(rho):
    """x+ = rho [[1, theta], [1 - theta, 1]] x, theta in [0, 1], S the open unit disc: with
    rho = 1/2 every A(theta) has ||A(theta)||_2 <= rho (1 + sqrt 5) / 2 < 1 (the norm is
    convex in theta, largest at the vertices), so |x|^2 is a common Lyapunov function and the
    robust safe DOA is S itself; with rho = 0.65 each A(theta) is Schur (constant theta:
    every trajectory converges, a few near the boundary leaving S on the way, as
    ||A(0)||_2 > 1) but switching between the vertices multiplies by
    rho^2 [[2, 1], [1, 1]], spectral radius 1.106 > 1 every two steps."""
    x, y, t = sp.symbols("x y theta")
    r = sp.nsimplify(rho)
    return System(f"switched_{rho}", (x, y), [r * (x + t * y), r * ((1 - t) * x + y)], [(-1.5, 1.5)] * 2,
                  g=[x**2 + y**2], disturbances={t: (0, 1)})


POINTS = np.random.default_rng(0).uniform(-1.5, 1.5, (3000, 2))
IN_S = (POINTS**2).sum(1) < 1


def test_known_answer_a_common_lyapunov_function_no_adversary_breaks_a_point_of_S():
    out = outer_estimate(switched(0.5), POINTS, steps=200)
    assert np.array_equal(out.broken, ~IN_S)
    assert np.all(out.step[~IN_S] == 0) and not out.undecided.any()


def test_known_answer_switching_breaks_what_constant_thetas_keep():
    system = switched(0.65)
    out = outer_estimate(system, POINTS, steps=300)
    constant = [name for name in out.adversaries if name.startswith("constant")]
    outside = int((~IN_S).sum())  # broken at step 0 by every adversary
    assert len(constant) == 3 and all(0 <= out.counts[name] - outside < 0.05 * IN_S.sum() for name in constant)
    assert out.broken[IN_S].mean() > 0.99  # the robust DOA is {0}: greedy drives the rest out
    i = int(np.nonzero(IN_S & out.broken)[0][0])
    adversary = next(a for a in adversaries(system) if a.name == out.by[i])
    ce = counterexample(system, POINTS[i], adversary, steps=300)
    # replayed in plain float arithmetic: safe until the last state, which is outside S
    assert all(system.g_point(s) < 1 for s in ce["states"][:-1]) and system.g_point(ce["states"][-1]) >= 1
    assert set(np.unique(ce["thetas"])) <= {0.0, 1.0} and len(ce["thetas"]) == ce["step"]


def test_theta_a_point_gives_the_nominal_systems_safe_set_of_trajectories():
    """Theta = {1}: every adversary is the nominal map, and the broken points are those whose
    nominal trajectory leaves S."""
    s = vdp_mu(disturbances={mu: (1, 1)})
    pts = np.random.default_rng(1).uniform(-3, 3, (2000, 2))
    out = outer_estimate(s, pts, steps=400)
    vdp = load_system("van_der_pol")
    x = torch.from_numpy(pts)
    left = ~(vdp.g_torch(x) < 1)
    for _ in range(400):
        x = vdp.f_torch(x)
        left |= ~(torch.isfinite(x).all(1) & (vdp.g_torch(x) < 1))
    assert np.array_equal(out.broken, left.numpy())


def test_known_answer_one_P_for_every_theta_proved_below_the_switching_limit_refused_past_it():
    """The switched map's vertices multiply to rho^2 [[2, 1], [1, 1]]: its robust stability
    limit is rho = 2 / (1 + sqrt 5) = 0.618, where ||A(theta)||_2 <= rho (1 + sqrt 5) / 2
    reaches 1. Just below it |x|^2 is a common Lyapunov function over all of Theta, proved by
    branch and bound on theta; just past it every A(theta) is still Schur, and the
    quadratic stage refuses with a theta and an x that V_P(A(theta) x) > V_P(x), re-checked
    here by plain evaluation of f."""
    from safedoa.certificates.quadratic import common_lyapunov

    assert common_lyapunov(switched(0.61), np.eye(2)).status == "verified"
    system = switched(0.63)
    out = common_lyapunov(system, np.eye(2))
    assert out.status == "falsified", out.summary()
    theta, x = out.counterexample["theta"], out.counterexample["x"]
    assert 0 <= theta[0] <= 1
    assert system.at(theta).spectral_radius < 1  # Schur there: only switching breaks it
    y = system.evaluate_point(x, theta)  # f is linear: f(x, theta) = A(theta) x
    assert y @ y > x @ x


def test_robust_value_iteration_is_the_nominal_one_on_a_point_and_above_it_on_an_interval():
    """The robust Zubov equation on a grid: with Theta = {1} it is `value_iteration` of the
    nominal system exactly; with mu in [0.8, 1.2] its sup over mu (the nominal mu among
    them) is a monotone operator above the nominal one, so its fixed point W is too."""
    from safedoa.truth.robust import robust_value_iteration
    from safedoa.truth.values import ValueFunctions, value_iteration

    kw = dict(max_iter=2000, tol=1e-8)
    nominal = value_iteration(ValueFunctions(load_system("van_der_pol")), 41, **kw)
    point = robust_value_iteration(vdp_mu(disturbances={mu: (1, 1)}), 41, **kw)
    assert np.array_equal(point.W, nominal.W) and point.iterations == nominal.iterations
    robust = robust_value_iteration(vdp_mu(), 41, **kw)
    assert robust.converged and np.all(robust.W >= nominal.W - 1e-12)
    assert (robust.W < 0.99).sum() < (nominal.W < 0.99).sum()  # a smaller estimate of the DOA


def test_the_robust_quadratic_roa_holds_against_every_adversary_and_a_point_is_the_nominal_one():
    """quadratic_certificate with disturbances: P of the centre, proved common to all of
    Theta, c1 from the worst case over Theta, c2 by the level search on X x Theta. No
    adversary breaks a point of {V_P <= c2}; Theta = {1} gives the nominal certificate."""
    from safedoa.certificates.quadratic import quadratic_certificate

    nominal = quadratic_certificate(load_system("van_der_pol"))
    point = quadratic_certificate(vdp_mu(disturbances={mu: (1, 1)}))
    assert (point.c1, point.c2, point.theta) == (nominal.c1, nominal.c2, None)
    q = quadratic_certificate(vdp_mu())
    assert q.status == "verified" and q.theta["common_lyapunov"]["status"] == "verified"
    assert 0 < q.c1 < nominal.c1 and q.c2 > q.c1
    rng = np.random.default_rng(0)
    x = rng.uniform(-2.5, 2.5, (20000, 2))
    x = x[np.einsum("bi,ij,bj->b", x, q.P, x) <= q.c2][:2000]
    out = outer_estimate(vdp_mu(), x, steps=500, P=q.P)
    assert len(x) == 2000 and not out.broken.any()


def test_known_answer_a_common_lyapunov_function_certifies_up_to_the_box_and_past_the_limit_is_refused():
    """The switched map without an obstacle on [-1, 1]^2: with rho = 1/2 the centre's V_P
    decreases for every theta everywhere, so the certified level reaches c2_max (the largest
    ellipse in X); with rho = 0.63 the quadratic stage refuses, naming a theta and an x."""
    from safedoa.certificates.quadratic import quadratic_certificate

    def free(rho):
        s = switched(rho)
        return System(s.name, s.states, s.f, [(-1, 1)] * 2, disturbances=s.disturbances)

    q = quadratic_certificate(free(0.5))
    assert q.status == "verified" and q.c2 >= 0.99 * q.c2_max
    with pytest.raises(ValueError, match=r"not proved a Lyapunov function for every theta: at theta = \[[0-9.]+\], "
                                         r"x = \[.+\]: V_P\(A\(theta\) x\) - V_P\(x\) = .+ > 0"):
        quadratic_certificate(free(0.63))


kappa = sp.Symbol("kappa")


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("which", ["mu", "mu and kappa"])
def test_enclosures_with_a_fresh_theta_each_step_contain_switched_trajectories(which, order):
    """reach.Reach with disturbances, and check's own: [f](X_j, Theta), the mean-value forms
    over Theta and the affine form with a new symbol per disturbance and step hold 10000
    trajectories of 20 cells under theta chosen at random at every step (half of them at the
    vertices)."""
    from safedoa.enclosures.reach import Reach

    if which == "mu":
        system = vdp_mu()
    else:
        f = [F_VDP[0], x2 + DT * (kappa * x1 + mu * (x1**2 - 1) * x2)]
        system = vdp_mu(f=f, disturbances={mu: (0.8, 1.2), kappa: (0.9, 1.1)})
    g = torch.Generator().manual_seed(0)
    c = (torch.rand(20, 2, generator=g, dtype=torch.float64) - 0.5) * 2.5
    lo, hi = c - 0.1, c + 0.1
    x = (lo.unsqueeze(1) + torch.rand(20, 500, 2, generator=g, dtype=torch.float64) * 0.2).reshape(-1, 2)
    tlo, thi = (torch.from_numpy(t) for t in system.Theta)
    P = torch.from_numpy(lyapunov_matrix(system.nominal().A))
    misses, seen = {"meet": 0, "affine": 0, "V": 0}, []

    def visit(j, idx, L, U, safe, aff):
        nonlocal x
        u = torch.rand(len(x), len(tlo), generator=g, dtype=torch.float64)
        u[: len(x) // 2] = u[: len(x) // 2].round()
        x = system.f_theta_torch(x, tlo + (thi - tlo) * u)
        pts = x.reshape(20, 500, 2)[idx]
        inside = lambda a, b: ((pts >= a[:, None]) & (pts <= b[:, None])).all(-1)  # noqa: E731
        misses["meet"] += int((~inside(L, U)).sum())
        misses["affine"] += int((~inside(*aff.hull())).sum())
        V = torch.einsum("bki,ij,bkj->bk", pts, P, pts).amax(1)
        misses["V"] += int((V > aff.quadratic_max(P)).sum())
        seen.append(idx.numel())
        last[:] = idx.tolist()
        return torch.zeros(idx.numel(), dtype=torch.bool)

    last = []
    Reach(system, order=order).run(lo, hi, 40, visit)
    assert len(seen) == 40 and len(last) >= 5
    # check's own enclosures with theta (checker.Reach), at the last step
    from safedoa.check import Checker
    from safedoa.check import Reach as CheckReach

    checker = Checker(system.states, system.f, system.g, P.numpy(), [], [], theta=system.disturbances)
    (L, U), _, vmax = CheckReach(checker, order=order).run(lo.numpy(), hi.numpy(), 40, P.numpy())
    pts, L, U, vmax = x.reshape(20, 500, 2).numpy()[last], L[last], U[last], vmax[last]  # the cells still in S
    misses["check"] = int((~((pts >= L[:, None]) & (pts <= U[:, None])).all(-1)).sum()) \
        + int((np.einsum("bki,ij,bkj->bk", pts, P.numpy(), pts).max(1) > vmax).sum())
    assert misses == {"meet": 0, "affine": 0, "V": 0, "check": 0}


def test_robust_growth_is_rechecked_holds_against_the_adversaries_and_a_widened_theta_is_refused():
    """Van der Pol with mu in [0.8, 1.2]: the growth from the robust quadratic ROA, a fresh mu
    at every step; check's own code re-proves every cell with theta, and refuses the same
    cells when Theta is widened by hand to [0.5, 1.5]. No adversary breaks a certified point,
    and the region holds most of what no adversary breaks."""
    from safedoa.certificates.grow import Core, Growth, grow_region
    from safedoa.certificates.quadratic import quadratic_certificate
    from safedoa.check import CELL_ARRAYS, Checker, GrowthClaim, check_cells
    from safedoa.problem.systems import van_der_pol_mu

    system = van_der_pol_mu(0.2)
    assert system.nominal().f == load_system("van_der_pol").f
    q = quadratic_certificate(system)
    region = grow_region(system, Core(q.P, q.c2), Growth(cells=10000))
    args = (GrowthClaim.of(region.summary(), 2), dict(zip(CELL_ARRAYS, region.arrays())), q.P, q.c2)
    assert check_cells(Checker(system.states, system.f, system.g, q.P, [], [], theta=system.disturbances), *args)["ok"]
    wide = Checker(system.states, system.f, system.g, q.P, [], [], theta=((mu, 0.5, 1.5),))
    bad = check_cells(wide, *args)
    assert not bad["ok"] and "not re-proved" in bad["reason"]
    x = system.lo + (system.hi - system.lo) * np.random.default_rng(0).random((5000, 2))
    out = outer_estimate(system, x, steps=1000, P=q.P)
    certified = region.cells.contains(x) | (np.einsum("bi,ij,bj->b", x, q.P, x) <= q.c2)
    assert not (certified & out.broken).any()
    assert (certified & ~out.broken).sum() > 0.8 * (~out.broken).sum()


def test_a_machine_that_slips_poles_is_undecided_on_a_short_horizon_and_diverged_on_a_long_one():
    """two_machine_damping from (0.9, 0.45) with the damping held at 0.6: the angle runs off
    (pole slipping), safely, for thousands of steps. Over 3000 steps the point is neither
    broken nor near the origin (undecided, and kept in the outer estimate); over 20000 it
    passes FAR times the box, which the replayed states show."""
    from safedoa.problem.systems import two_machine_damping
    from safedoa.truth.robust import FAR, Adversary

    system, x0 = two_machine_damping(0.4, 0.6), np.array([[0.9, 0.45]])
    held = Adversary("constant (0.6,)", "constant", (0.6,))
    short = outer_estimate(system, x0, steps=3000)
    assert short.undecided[0] and not short.broken[0]
    ce = counterexample(system, x0[0], held, steps=20000)
    assert ce["why"] == "diverged" and 3000 < ce["step"] < 20000
    assert np.abs(ce["states"][-1]).max() > FAR * 1.0 and all(system.g_point(s) < 1 for s in ce["states"])


def test_the_quadratic_stage_needs_f_0_theta_identically_0_not_only_at_the_sampled_theta():
    """A term in mu alone that vanishes at every theta the definition samples, and nowhere
    else: the definition accepts it, the quadratic stage's symbolic check refuses it."""
    from safedoa.certificates.quadratic import quadratic_certificate

    bump = sp.Mul(*[mu - sp.Float(t[0]) for t in vdp_mu().theta_samples()])
    s = vdp_mu(f=[F_VDP[0] + bump, F_VDP[1]])
    with pytest.raises(ValueError, match=r"f\(0, theta\) is not identically 0 on Theta"):
        quadratic_certificate(s)


def test_a_robust_certificate_file_states_theta_and_check_re_proves_it_from_the_file(tmp_path):
    """certify writes the statement with Theta and no network; check rebuilds x+ = f(x, theta)
    from the file, re-proves (q) on boxes of X x Theta (and c1's closed form from its own
    bounds of A(theta) over Theta) and the cells with a fresh theta at every step; a
    certified point holds against the adversaries; member and plot read it."""
    import json

    from safedoa.certificates.region import load_region
    from safedoa.check import check_certificate

    (tmp_path / "vdp_mu.py").write_text(VDP_MU)
    path = tmp_path / "c.json"
    out = run("certify", f"{tmp_path / 'vdp_mu.py'}:vdp_mu", "--no-network", "--cells", 10000, "--grid", 31,
              "--out", path)
    assert out.returncode == 0, out.stderr
    assert "a robust safe ROA, for every sequence theta_k in Theta = mu in [0.8, 1.2]" in out.stdout
    cert = json.loads(path.read_text())
    assert cert["statement"]["disturbances"] == [["mu", 0.8, 1.2]] and cert["model_file"] is None
    assert cert["areas"]["reference"].startswith("outer estimate") and cert["areas"]["grown_coverage"] > 0.8
    report = check_certificate(path)
    assert report["valid"], report
    assert "robust safe ROA: for every sequence theta_k in Theta" in report["claim"]
    assert any("theta_k is any point of Theta" in line for line in report["statement"])
    region = load_region(path)
    assert region.mlp is None and region.system.disturbances == ((mu, 0.8, 1.2),)
    x = np.random.default_rng(1).uniform(-3, 3, (4000, 2))
    inside, _ = region.contains(x)
    assert inside.sum() > 500
    assert not outer_estimate(region.system, x[inside], steps=300).broken.any()
    out = run("plot", path, "--grid", 41, "--out", tmp_path / "c.png")
    assert out.returncode == 0 and (tmp_path / "c.png").stat().st_size > 10000, out.stderr


def _widen(path, out, name, was, wide):
    """The certificate at `path` with the disturbance `name` widened in its statement and its
    quadratic certificate from `was` to `wide` (the digest recomputed) and the theta column of its leaves of (q) and (L)
    mapped onto `wide`, so that they partition the wider X x Theta: at `out`."""
    import hashlib
    import io
    import json

    from safedoa.problem.statement import digest_of

    data = json.loads(path.read_text())
    data["statement"]["disturbances"] = [[name, *wide]]
    data["statement_sha256"] = digest_of(data["statement"])
    if isinstance(data["quadratic"].get("theta"), dict):  # as the statement: else the obligation disturbances fails
        data["quadratic"]["theta"]["Theta"] = [[name, *wide]]
    with np.load(path.with_name(data["leaves_file"])) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    for k in [k for k in arrays if k.endswith(("_lo", "_hi")) and k[:-3] in ("q", "L")]:
        arrays[k][:, -1] = wide[0] + (arrays[k][:, -1] - was[0]) * (wide[1] - wide[0]) / (was[1] - was[0])
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    leaves = out.with_name(out.stem + ".leaves.npz")
    leaves.write_bytes(buf.getvalue())
    data["leaves_file"], data["leaves_sha256"] = leaves.name, hashlib.sha256(buf.getvalue()).hexdigest()
    out.write_text(json.dumps(data))
    return out


def test_a_robust_certificate_with_theta_widened_by_hand_is_refused(tmp_path):
    """Theta widened in the file, the digest recomputed and (q)'s leaves stretched to partition
    the wider X x Theta (all a forger can do without new proofs): check refuses it, naming a
    leaf or a cell it cannot re-prove; a statement that names a state as a disturbance, an
    inverted interval or an empty list is refused as data."""
    import json

    from safedoa.certificates.certfile import write_certificate
    from safedoa.certificates.grow import Growth
    from safedoa.certificates.pipeline import certify
    from safedoa.check import check_certificate, read_certificate
    from safedoa.problem.statement import Statement, StatementError

    cert, leaves = certify(vdp_mu(), None, grow=Growth(cells=10000), grid=21)
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    assert check_certificate(path)["valid"]
    _widen(path, tmp_path / "w.json", "mu", (0.8, 1.2), (0.5, 1.5))
    report = check_certificate(tmp_path / "w.json")
    assert not report["valid"]
    reasons = [r.get("reason", "") for r in report["conditions"].values()] + [report.get("cells", {}).get("reason", "")]
    assert any("is not re-proved" in r for r in reasons), report
    st = json.loads(path.read_text())["statement"]
    for change, said in (([["x1", 0.8, 1.2]], "is also a state"), ([["mu", 1.2, 0.8]], "lo <= hi"),
                         ([], "'mu' is not a declared state or disturbance")):
        with pytest.raises(StatementError, match=said):
            Statement.of_json(st | {"disturbances": change})
    nominal = Statement.of(load_system("van_der_pol")).to_json()
    assert "disturbances" not in nominal and Statement.of_json(nominal).disturbances == ()
    data = json.loads(path.read_text()) | {"verified": True}
    (tmp_path / "v.json").write_text(json.dumps(data))
    with pytest.raises(Exception, match="claims verified neural levels and names no model file"):
        read_certificate(tmp_path / "v.json")


def test_delta_0_reproduces_the_nominal_certificate_to_the_cell():
    """van_der_pol_mu(0), Theta = {1}, is certified as van_der_pol itself: the same P and
    levels, a statement without disturbances, and the same grown cells to the cell."""
    from safedoa.certificates.grow import Growth
    from safedoa.certificates.pipeline import certify
    from safedoa.problem.systems import van_der_pol_mu

    grow = Growth(cells=10000)
    a, la = certify(load_system("van_der_pol"), None, grow=grow, grid=21)
    b, lb = certify(van_der_pol_mu(0.0), None, grow=grow, grid=21)
    assert a["P"] == b["P"] and (a["c1"], a["c2_quadratic"]) == (b["c1"], b["c2_quadratic"])
    assert "disturbances" not in b["statement"] and a["areas"]["grown_roa"] == b["areas"]["grown_roa"]
    assert all(np.array_equal(u, v) for u, v in zip(la["cells"], lb["cells"]))


def test_the_exports_of_q_quantify_theta_as_inputs_with_their_bounds(tmp_path):
    """export --quadratic writes (q) on X x Theta: theta an input after the states with its
    bounds, the ONNX model equal to V_P(f(x, theta)) - V_P(x) evaluated in floats, and the
    exported formulas agree with the condition at random points of X x Theta; above the
    certified level the engine's counterexample (an x and a theta) satisfies both."""
    import onnxruntime as ort

    from safedoa.certificates.quadratic import quadratic_certificate, quadratic_condition
    from safedoa.exports.export import outputs, smt2_counterexample, vnnlib_counterexample
    from safedoa.search.verify import FALSIFIED, Budget, Limit, verify

    (tmp_path / "vdp_mu.py").write_text(VDP_MU)
    spec = f"{tmp_path / 'vdp_mu.py'}:vdp_mu"
    system = load_system(spec)
    q = quadratic_certificate(system)
    out = run("export", spec, "--quadratic", "--c1", q.c1, "--c2", 3 * q.c2, "--out", tmp_path / "e")
    assert out.returncode == 0, out.stderr
    smt, vnn = (tmp_path / "e" / "q.smt2").read_text(), (tmp_path / "e" / "q.vnnlib").read_text()
    assert "(assert (<= 0.8 x2))" in smt and "(assert (<= x2 1.2))" in smt
    assert "(assert (>= X_2 0.8))" in vnn and "(assert (<= X_2 1.2))" in vnn
    cond = quadratic_condition(system, q.P, q.c1, 1e-4).with_premise(Limit("V", hi=3 * q.c2))
    sess = ort.InferenceSession((tmp_path / "e" / "model.onnx").read_bytes())
    run_onnx = lambda pts: np.concatenate([sess.run(None, {"X": p[None, :]})[0] for p in pts])  # noqa: E731
    pts = np.random.default_rng(0).uniform(cond.lo, cond.hi, (200, 3))
    names = outputs([cond])
    y = run_onnx(pts)
    V = lambda z: np.einsum("bi,ij,bj->b", z, q.P, z)  # noqa: E731
    fx = np.stack([pts[:, 0] - 0.1 * pts[:, 1],
                   pts[:, 1] + 0.1 * (pts[:, 0] + pts[:, 2] * (pts[:, 0] ** 2 - 1) * pts[:, 1])], 1)
    np.testing.assert_allclose(y[:, names.index("dV")], V(fx) - V(pts[:, :2]), rtol=1e-9, atol=1e-9)
    want = [cond.violates(p) for p in pts]
    assert [smt2_counterexample(smt, p) for p in pts] == want
    assert [vnnlib_counterexample(vnn, p, v) for p, v in zip(pts, y)] == want
    assert 0 < sum(want) < len(pts)
    r = verify(cond, Budget(boxes=1_000_000))
    assert r.status == FALSIFIED and cond.lo[2] <= r.counterexample[2] <= cond.hi[2]
    x = np.array(r.counterexample)
    assert smt2_counterexample(smt, x) and vnnlib_counterexample(vnn, x, run_onnx(x[None])[0])
    out = run("export", spec, "--quadratic", "--c2", q.c2, "--out", tmp_path / "f")
    assert out.returncode == 2 and "--c1 is needed" in out.stderr and not (tmp_path / "f").exists()


def test_the_value_guided_adversary_breaks_points_and_its_theta_sequence_replays(vdp_model):
    """With the nominal Van der Pol network as the value W, the adversary that maximises
    W(f(x, theta)) breaks points of mu in [0.7, 1.3] that the nominal system keeps, and the
    theta sequence of one replays in plain float evaluation."""
    from safedoa.problem.systems import van_der_pol_mu
    from safedoa.truth.robust import Adversary

    mlp, _ = vdp_model
    system = van_der_pol_mu(0.3)
    x = np.random.default_rng(2).uniform(system.lo, system.hi, (2000, 2))
    out = outer_estimate(system, x, steps=3000, W=mlp)
    assert "greedy on W" in out.adversaries
    nominal = outer_estimate(system.nominal(), x, steps=3000)
    guided = Adversary("greedy on W", "greedy", score="W")
    kept = np.nonzero(~nominal.broken & out.broken)[0][:40]  # the nominal system keeps them
    c = next(c for c in (counterexample(system, x[i], guided, steps=3000, W=mlp) for i in kept) if c is not None)
    assert c["why"] in ("left S", "settled", "diverged") and c["adversary"] == "greedy on W"
    assert np.all((c["thetas"] >= 0.7) & (c["thetas"] <= 1.3))
    with pytest.raises(ValueError, match="needs a value W"):
        counterexample(system, x[0], guided)


def pendulum_d(lo=0.4, hi=0.6):
    """A damped pendulum with its damping d uncertain in [lo, hi], and its energy as L."""
    h = sp.Rational(1, 20)
    return System("pendulum_d", (x1, x2), [x1 + h * x2, x2 - h * (sp.sin(x1) + nu * x2)], [(-3, 3), (-3, 3)],
                  dt=0.05, lyapunov=1 - sp.cos(x1) + x2**2 / 2, disturbances={nu: (lo, hi)})


def test_a_lyapunov_core_for_every_theta_is_certified_checked_and_holds_against_the_adversaries(tmp_path):
    """(L) on boxes of X x Theta: the energy's level is certified for every damping in
    [0.4, 0.6], check re-proves (q) and (L) from the file, no adversary breaks a point of the
    core, and the same leaves with Theta widened by hand to [0.1, 0.6] are refused."""

    from safedoa.certificates.certfile import write_certificate
    from safedoa.certificates.pipeline import certify
    from safedoa.check import check_certificate
    from safedoa.enclosures.bounds import SymbolicFunction

    system = pendulum_d()
    cert, leaves = certify(system, None, grid=21)
    level = cert["lyapunov"]["level"]
    assert 1.0 < level < 2.0 and leaves["L"][0].shape[1] == 3  # boxes of X x Theta, below the separatrix (2)
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    report = check_certificate(path)
    assert report["valid"] and report["conditions"]["L"]["ok"], report
    x = np.random.default_rng(3).uniform(-3, 3, (20000, 2))
    core = SymbolicFunction(system.lyapunov, system.states)(torch.from_numpy(x)).numpy() <= level
    assert core.sum() > 1000
    assert not outer_estimate(system, x[core], steps=2000).broken.any()
    report = check_certificate(_widen(path, tmp_path / "w.json", "nu", (0.4, 0.6), (0.1, 0.6)))
    assert not report["valid"] and report["failed"] in ("(q)", "(L)"), report  # (q)'s leaves do not partition it


def test_a_nominal_network_is_proved_robust_by_s_on_X_x_Theta_and_check_re_proves_it(vdp_model, tmp_path):
    """Chapter 6's network of the nominal Van der Pol system, given for mu in [0.8, 1.2]: (s)
    is proved on boxes of X x Theta (W_N reads x, f(x, mu) every column), check re-proves its
    leaves, no adversary breaks a point of {W_N <= w2}, and the same leaves with Theta
    widened by hand are refused; the paper form is refused with disturbances."""
    from safedoa.certificates.certfile import write_certificate
    from safedoa.certificates.pipeline import certify
    from safedoa.check import check_certificate
    from safedoa.problem.systems import van_der_pol_mu

    mlp, model = vdp_model
    system = van_der_pol_mu(0.2)
    cert, leaves = certify(system, mlp, model_file=str(model), grid=21)
    assert cert["verified"] and cert["w2"] > 0.3 and leaves["s"][0].shape[1] == 3, cert.get("reason")
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    report = check_certificate(path)
    assert report["valid"] and report["conditions"]["s"]["ok"], report
    x = np.random.default_rng(4).uniform(system.lo, system.hi, (20000, 2))
    with torch.no_grad():
        core = mlp(torch.from_numpy(x)).numpy() <= cert["w2"]
    # the core held 2414 of the points here, 1993 on an AVX-512 machine before the kernels were
    # pinned: a non-trivial core (5% of X) is asserted, which any of those networks meets twice over
    assert core.sum() > 1000 and not outer_estimate(system, x[core], steps=2000, W=mlp).broken.any()
    report = check_certificate(_widen(path, tmp_path / "w.json", "mu", (0.8, 1.2), (0.2, 1.8)))
    reasons = [r.get("reason", "") for r in report["conditions"].values()]
    assert not report["valid"] and any("is not re-proved" in r for r in reasons), report
    with pytest.raises(ValueError, match=r"shell form \(s\) only"):
        certify(system, mlp, form="paper", grid=21)


# ---- the robust learner: W_N on the robust Zubov equation -----------------------------------

TINY = dict(hidden=(8, 8), collocation=512, data=64, epochs=3, batch=64, refine_rounds=2, refine_sample=4000,
            refine_copies=3, alpha_scale=1.0)


def test_the_robust_learner_on_theta_a_point_is_the_nominal_learner_number_for_number():
    """Theta = {1} runs the robust code (images at the theta set, the adversaries' targets,
    the max in every loss) and trains, weight for weight, the network that the nominal
    learner trains for van_der_pol, refinement rounds included."""
    from safedoa.learning.learner import Settings, train
    from safedoa.problem.systems import van_der_pol_mu

    s = Settings(**TINY)
    point = van_der_pol_mu(0.0)
    assert point.disturbances
    a, b = train(load_system("van_der_pol"), s, progress=False), train(point, s, progress=False)
    assert all(np.array_equal(p, q) for p, q in zip(a.weights + a.biases, b.weights + b.biases))
    assert b.metadata["disturbances"] == [["mu", 1.0, 1.0]] and "disturbances" not in a.metadata


def test_the_robust_losses_take_the_max_over_the_theta_set_and_targets_the_worst_adversary():
    """The theta set holds Theta's vertices and fresh samples; the loss's W_N(f(x)) is the max
    over it (against a plain evaluation of f(x, theta) and W_N point by point); a target is at
    least the one of every constant theta, so the robust targets dominate the nominal ones."""
    from safedoa.enclosures.network import MLP
    from safedoa.learning.learner import (
        Settings,
        data_targets,
        images,
        loss_terms,
        make_network,
        theta_set,
        value_functions,
    )
    from safedoa.problem.systems import van_der_pol_mu

    system, s = van_der_pol_mu(0.3), Settings(**TINY)
    thetas = theta_set(system, s, key=3)
    assert thetas.shape == (2 + s.theta_samples, 1) and {0.7, 1.3} <= set(thetas[:, 0].tolist())
    assert not torch.equal(thetas, theta_set(system, s, key=4)) and torch.equal(thetas, theta_set(system, s, key=3))
    gen = torch.Generator().manual_seed(1)
    net = make_network(2, (6, 5), torch.float64, gen)
    W = MLP.from_module(net).point
    x = torch.rand(40, 2, dtype=torch.float64, generator=gen) * 4 - 2
    fx, xi = images(system, x, thetas), value_functions(system, s).xi(x)
    with torch.no_grad():
        res = loss_terms(net, x, fx, xi, x[:0], x[:0, 0], s)[1]
    wf = [max(W(system.evaluate_point(p, t)) for t in thetas.numpy()) for p in x.numpy()]
    r = [W(p) - b - c * (1 - b) for p, b, c in zip(x.numpy(), wf, xi.tolist())]
    assert float(res) == pytest.approx(np.mean(np.square(r)), rel=1e-10)
    z = torch.from_numpy(np.random.default_rng(2).uniform(system.lo, system.hi, (300, 2)))
    robust = data_targets(system, s, z)
    for t in system.Theta:
        assert (robust >= data_targets(system.at(t), s, z) - 1e-12).all()
    assert robust.mean() > data_targets(system.nominal(), s, z).mean()


def test_the_robust_zubov_residual_of_the_trained_network_is_below_the_chapters_figure(vdp_mu_model):
    """Chapter 10's network of van_der_pol_mu(0.2), trained on the robust Zubov equation: on a
    grid over X that is none of its training points, the mean robust residual (its sup over
    11 values of mu) is below 0.02, the bound chapter 10 states."""
    from safedoa.learning.learner import evaluate
    from safedoa.problem.systems import van_der_pol_mu

    mlp, _ = vdp_mu_model
    system = van_der_pol_mu(0.2)
    e = evaluate(system, mlp, grid=51)
    assert e["residual_mean"] < 0.02, e


def test_the_exports_of_s_quantify_theta_and_agree_with_the_network(vdp_mu_model, tmp_path):
    """export of (s) for a system with disturbances: theta an input after the states with its
    bounds, the ONNX model's W_N(f(x, theta)) - W_N(x) equal to the network's, and the SMT2 and
    VNN-LIB formulas agree with the condition at random points of X x Theta."""
    import onnxruntime as ort

    from safedoa.certificates.certificate import condition_s, functions
    from safedoa.certificates.quadratic import quadratic_certificate
    from safedoa.exports.export import outputs, smt2_counterexample, vnnlib_counterexample
    from safedoa.problem.systems import van_der_pol_mu

    mlp, model = vdp_mu_model
    (tmp_path / "vdp_mu.py").write_text("from safedoa.problem.systems import van_der_pol_mu\nvdp_mu = van_der_pol_mu(0.2)\n")
    system, q = van_der_pol_mu(0.2), quadratic_certificate(van_der_pol_mu(0.2))
    out = run("export", f"{tmp_path / 'vdp_mu.py'}:vdp_mu", "--weights", model, "--c2", q.c2, "--w2", 0.6,
              "--out", tmp_path / "e")
    assert out.returncode == 0, out.stderr
    smt, vnn = (tmp_path / "e" / "s.smt2").read_text(), (tmp_path / "e" / "s.vnnlib").read_text()
    assert "(assert (<= 0.8 x2))" in smt and "(assert (>= X_2 0.8))" in vnn and "(assert (<= X_2 1.2))" in vnn
    cond = condition_s(system, functions(system, mlp, q.P, crown=False), q.c2, 0.6, 1e-6)
    sess = ort.InferenceSession((tmp_path / "e" / "model.onnx").read_bytes())
    pts = np.random.default_rng(1).uniform(cond.lo, cond.hi, (300, 3))
    y = np.concatenate([sess.run(None, {"X": p[None, :]})[0] for p in pts])
    x, theta = torch.from_numpy(pts[:, :2]), torch.from_numpy(pts[:, 2:])
    with torch.no_grad():
        dW = (mlp(system.f_theta_torch(x, theta)) - mlp(x)).numpy()
    np.testing.assert_allclose(y[:, outputs([cond]).index("dW")], dW, rtol=1e-9, atol=1e-9)
    want = [cond.violates(p) for p in pts]
    assert [smt2_counterexample(smt, p) for p in pts] == want
    assert [vnnlib_counterexample(vnn, p, v) for p, v in zip(pts, y)] == want
