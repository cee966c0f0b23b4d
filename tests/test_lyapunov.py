"""A symbolic Lyapunov candidate as a core (safedoa/certificates/lyapunov.py): the step difference's
bounds enclose sampled values and keep the O(dt) cancellation, the level certified on
power_4d holds by simulation, and check re-proves (L) and refuses a raised level."""
import json

import numpy as np
import pytest
import sympy as sp
import torch
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa import System
from safedoa.certificates.lyapunov import StepDifference, find_lyapunov_level
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.enclosures.network import MLP
from safedoa.problem.systems import load_system

P4 = load_system("power_4d")


def pendulum():
    x, y = sp.symbols("x y")
    dt = sp.Rational(1, 20)
    return System(name="pendulum", states=[x, y], f=[x + dt * y, y + dt * (-sp.sin(x) - y / 2)],
                  domain=[(-2, 2), (-2, 2)], dt=dt, lyapunov=y**2 / 2 + 1 - sp.cos(x) + x * y / 10 + x**2 / 40)


@pytest.mark.parametrize("system", [P4, pendulum()], ids=lambda s: s.name)
def test_step_difference_bounds_enclose_samples_and_keep_the_cancellation(system):
    g = torch.Generator().manual_seed(0)
    lo_X, hi_X = torch.from_numpy(system.lo), torch.from_numpy(system.hi)
    c = lo_X + (hi_X - lo_X) * torch.rand(200, system.n, generator=g, dtype=torch.float64) * 0.8 + 0.1 * (hi_X - lo_X)
    lo, hi = c - 0.1, c + 0.1
    d = StepDifference(system.lyapunov, system)
    L, U, _ = d.bounds_and_widths(lo, hi)
    x = lo.unsqueeze(1) + torch.rand(200, 300, system.n, generator=g, dtype=torch.float64) * 0.2
    v = d(x.reshape(-1, system.n)).reshape(200, 300)
    assert bool(((v >= L[:, None]) & (v <= U[:, None])).all())
    nat = d.parts["diff"].natural(lo, hi)
    # the difference of two enclosures loses the O(dt) cancellation; the explicit form keeps it
    assert float(torch.median((U - L) / (nat[1] - nat[0]))) < 0.2


def test_the_certified_energy_level_of_power_4d_holds_by_simulation():
    q = quadratic_certificate(P4, budget=__import__("safedoa.search.verify", fromlist=["Budget"]).Budget(boxes=20_000))
    core = find_lyapunov_level(P4, P4.lyapunov, q.P, q.c2, top=8.0)
    assert core.level > 2.5 and core.result.status == "verified"
    # 2000 points of {x in X : L <= level}: L decreases along each trajectory while V_P > c2
    g = torch.Generator().manual_seed(1)
    x = -3.5 + 7 * torch.rand(200_000, 4, generator=g, dtype=torch.float64)
    Lf = lambda z: torch.from_numpy(np.array([float(core.L.subs(dict(zip(P4.states, p)))) for p in z.numpy()]))  # noqa: E731
    from safedoa.enclosures.bounds import SymbolicFunction
    L = SymbolicFunction(core.L, P4.states)
    x = x[L(x) <= core.level][:2000]
    assert len(x) == 2000 and torch.allclose(Lf(x[:5]), L(x[:5]))
    P = torch.from_numpy(q.P)
    for _ in range(3000):
        outside = torch.einsum("bi,ij,bj->b", x, P, x) > q.c2
        if not outside.any():
            break
        y = P4.f_torch(x)
        assert bool((L(y[outside]) < L(x[outside])).all()) and bool(P4.in_box(y[outside]).all())
        x = y
    assert not outside.any(), "trajectories from the L core did not reach the quadratic ROA in 3000 steps"


def test_check_re_proves_the_lyapunov_core_and_refuses_a_raised_level(tmp_path):
    rng = np.random.default_rng(0)
    mlp = MLP((rng.normal(size=(8, 4)), rng.normal(size=(1, 8))), (rng.normal(size=8) * 0.3, rng.normal(size=1)))
    model = mlp.save(tmp_path / "m.npz")
    out = tmp_path / "c.json"
    r = run("certify", "power_4d", "--model", model, "--out", out, "--cells", "4000", "--split", "0", "--max-boxes", "20000",
            "--quad-max-boxes", "20000", "--json")
    assert r.returncode == 0, r.stderr
    cert = json.loads(out.read_text())
    assert cert["lyapunov"]["level"] > 2.5 and cert["growth"]["core_cells"] > 0 and not cert["verified"]
    assert cert["areas"]["lyapunov_coverage"] > 0.1
    c = run("check", out, "--json")
    report = json.loads(c.stdout)
    assert c.returncode == 0 and report["valid"] and report["conditions"]["L"]["ok"], report
    raised = tmp_path / "raised.json"
    raised.write_text(json.dumps({**cert, "lyapunov": {**cert["lyapunov"], "level": cert["lyapunov"]["level"] + 1}}))
    bad = json.loads(run("check", raised, "--json").stdout)
    assert not bad["valid"] and not bad["conditions"]["L"]["ok"]


PENDULUM_FILE = '''
import sympy as sp
from safedoa import System
x, y = sp.symbols("x y")
dt = sp.Rational(1, 20)
pendulum = System(name="pendulum", states=[x, y], f=[x + dt * y, y + dt * (-sp.sin(x) - y / 2)],
                  domain=[(-2, 2), (-2, 2)], dt=dt)
L = y**2 / 2 + 1 - sp.cos(x) + x * y / 10 + x**2 / 40
'''


def test_a_candidate_given_apart_is_certified_checked_and_exported(tmp_path):
    """`--lyapunov FILE:NAME`: certify records L in the certificate's statement, check re-proves
    (L) with it without the file, refuses to tie it to the file once the file says otherwise,
    and export writes (L) as formulas that agree with the condition's own re-check."""
    from safedoa.certificates.lyapunov import condition_L, lyapunov_functions
    from safedoa.exports.export import smt2_counterexample
    from safedoa.problem.statement import Statement
    from safedoa.problem.systems import load_system, with_lyapunov
    from safedoa.truth.values import lyapunov_matrix

    user = tmp_path / "pend.py"
    user.write_text(PENDULUM_FILE)
    rng = np.random.default_rng(0)
    mlp = MLP((rng.normal(size=(8, 2)), rng.normal(size=(1, 8))), (rng.normal(size=8) * 0.3, rng.normal(size=1)))
    model, out = mlp.save(tmp_path / "m.npz"), tmp_path / "c.json"
    r = run("certify", f"{user}:pendulum", "--model", model, "--out", out, "--lyapunov", f"{user}:L",
            "--cells", "2000", "--max-boxes", "20000", "--json")
    assert r.returncode == 0, r.stderr
    cert = json.loads(out.read_text())
    ly = cert["lyapunov"]
    assert ly["level"] > 0.1 and "spec" not in ly
    assert Statement.of_json(cert["statement"]).lyapunov == with_lyapunov(load_system(f"{user}:pendulum"), f"{user}:L").lyapunov
    report = json.loads(run("check", out, "--json").stdout)
    assert report["valid"] and report["conditions"]["L"]["ok"], report
    system = with_lyapunov(load_system(f"{user}:pendulum"), f"{user}:L")
    level = 100.0  # all of X: points near its sides leave it, points on both sides
    r = run("export", f"{user}:pendulum", "--weights", model, "--c2", repr(cert["c2_quadratic"]), "--w2", "0",
            "--lyapunov", f"{user}:L", "--lyapunov-level", repr(level), "--format", "smt2", "--out", tmp_path / "x")
    assert r.returncode == 0, r.stderr
    cond = condition_L(system, lyapunov_functions(system, system.lyapunov, lyapunov_matrix(system.A)),
                       cert["c2_quadratic"], level)
    smt = (tmp_path / "x" / "L.smt2").read_text()
    pts = np.random.default_rng(1).uniform(system.lo, system.hi, (200, 2))
    want = [cond.violates(p) for p in pts]
    assert [smt2_counterexample(smt, p) for p in pts] == want and 0 < sum(want) < len(pts), sum(want)
    user.write_text(PENDULUM_FILE.replace("x**2 / 40", "x**2 / 20"))  # another candidate under the same name
    assert json.loads(run("check", out, "--json").stdout)["valid"]  # the certificate's own L: the file is not read
    changed = json.loads(run("check", out, "--lyapunov", f"{user}:L", "--json").stdout)
    assert not changed["valid"] and "the Lyapunov candidate L differs" in changed["reason"], changed
