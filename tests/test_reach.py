"""Enclosures of f^j over boxes (safedoa/enclosures/reach.py, and check's own): every sampled trajectory
inside at every step, the affine form tighter than the box forms where trajectories rotate,
and a known answer in 4-D."""
import numpy as np
import pytest
import sympy as sp
import torch

from safedoa import System
from safedoa.certificates.grow import Core, Growth, grow_region
from safedoa.check import CELL_ARRAYS, Checker, GrowthClaim, check_cells
from safedoa.check import Reach as CheckReach
from safedoa.enclosures.reach import Reach, widths
from safedoa.problem.systems import load_system

CELLS, POINTS = 20, 500  # 10 000 sampled trajectories per system


def sampled_cells(system, side, seed=0):
    """CELLS boxes of the given side around points of the inner half of X, POINTS uniform
    samples in each."""
    g = torch.Generator().manual_seed(seed)
    lo_X, hi_X = torch.from_numpy(system.lo), torch.from_numpy(system.hi)
    c = (lo_X + hi_X) / 2 + (torch.rand(CELLS, system.n, generator=g, dtype=torch.float64) - 0.5) * (hi_X - lo_X) / 2
    lo, hi = c - side / 2, c + side / 2
    x = lo.unsqueeze(1) + torch.rand(CELLS, POINTS, system.n, generator=g, dtype=torch.float64) * side
    return lo, hi, x


def P_of(system):
    import scipy.linalg
    return scipy.linalg.solve_discrete_lyapunov(system.A.T, np.eye(system.n))


SYSTEMS = [("power_4d", 0.35, 80), ("van_der_pol", 0.2, 30), ("two_machine", 0.1, 30),
           ("tests/user_systems.py:slow", 0.2, 60), ("tests/user_systems.py:flow3", 0.2, 60),
           ("tests/user_systems.py:duffing4", 0.2, 80)]


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("spec,side,steps", SYSTEMS)
def test_enclosures_contain_sampled_trajectories_at_every_step(spec, side, steps, order):
    """The affine form of first and of second order (`order`)."""
    system = load_system(spec)
    lo, hi, x = sampled_cells(system, side)
    P = torch.from_numpy(P_of(system))
    x = x.reshape(-1, system.n)
    misses = {"meet": 0, "affine": 0, "V": 0, "check": 0}
    seen = []

    def visit(j, idx, L, U, safe, aff):
        nonlocal x
        x = system.f_torch(x)
        pts = x.reshape(CELLS, POINTS, system.n)[idx]
        inside = lambda a, b: ((pts >= a[:, None]) & (pts <= b[:, None])).all(-1)  # noqa: E731
        misses["meet"] += int((~inside(L, U)).sum())
        misses["affine"] += int((~inside(*aff.hull())).sum())
        V = torch.einsum("bki,ij,bkj->bk", pts, P, pts).amax(1)
        misses["V"] += int((V > aff.quadratic_max(P)).sum())
        seen.append(idx.numel())
        return torch.zeros(idx.numel(), dtype=torch.bool)

    Reach(system, order=order).run(lo, hi, steps, visit)
    assert len(seen) == steps and seen[-1] > 0, "trajectories left S or the enclosures stopped early"
    # check's own enclosures, at the last step
    checker = Checker(system.states, system.f, system.g, P.numpy(), [], [])
    (L, U), ok, vmax = CheckReach(checker, order=order).run(lo.numpy(), hi.numpy(), steps, P.numpy())
    pts = x.reshape(CELLS, POINTS, system.n).numpy()
    # cells whose samples diverge (coupled_duffing_4d's beyond its saddles) have no finite
    # enclosure, and one that is NaN proves nothing: the others must be enclosed
    kept = np.abs(np.nan_to_num(pts, nan=np.inf)).max((1, 2)) < 1e6
    assert kept.sum() >= CELLS // 2
    pts, L, U, vmax = pts[kept], L[kept], U[kept], vmax[kept]
    misses["check"] += int((~((pts >= L[:, None]) & (pts <= U[:, None])).all(-1)).sum())
    misses["check"] += int((np.einsum("bki,ij,bkj->bk", pts, P.numpy(), pts).max(1) > vmax).sum())
    assert misses == {"meet": 0, "affine": 0, "V": 0, "check": 0}


def test_the_affine_form_is_tighter_than_the_box_forms_in_4d():
    """power_4d's weakly damped oscillators: the box forms wrap, the affine form less."""
    system = load_system("power_4d")
    lo, hi, _ = sampled_cells(system, 0.35)
    box, aff = widths(system, lo, hi, 50, False), widths(system, lo, hi, 50, True)
    assert np.all(aff <= box)
    assert aff[49] < 0.9 * box[49], (aff[49], box[49])


def rotation_4d(theta=0.3, rho=0.98):
    """x+ = rho R(theta) x in the planes (x1, x2) and (x3, x4): a slow rotation with
    contraction, whose whole box X = [-1, 1]^4 is the safe DOA (no obstacle)."""
    xs = sp.symbols("x1:5")
    c, s, r = sp.cos(theta), sp.sin(theta), sp.Float(rho)
    f = [r * (c * xs[0] - s * xs[1]), r * (s * xs[0] + c * xs[1]),
         r * (c * xs[2] - s * xs[3]), r * (s * xs[2] + c * xs[3])]
    return System(name="rotation_4d", states=xs, f=f, domain=[(-1, 1)] * 4)


def test_known_answer_every_inner_cell_of_a_slow_4d_rotation_joins_and_is_rechecked():
    system = rotation_4d()
    P = P_of(system)  # P = I / (1 - rho^2): {V_P <= c2} is the ball of radius sqrt(c2 (1 - rho^2))
    c2 = 0.99 / (1 - 0.98**2)
    region = grow_region(system, Core(P, c2), Growth(shape=(8, 8, 8, 8), steps=80))
    mask = region.cells.mask()
    assert mask[1:-1, 1:-1, 1:-1, 1:-1].all(), f"{(~mask[1:-1, 1:-1, 1:-1, 1:-1]).sum()} inner cells left out"
    growth = GrowthClaim.of(region.summary(), 4)
    checker = Checker(system.states, system.f, system.g, P, [], [])
    arrays = dict(zip(CELL_ARRAYS, region.arrays()))
    assert check_cells(checker, growth, arrays, P, c2)["ok"]
    fewer = arrays["cells_steps"].copy()
    late = int(np.argmax(np.where(arrays["cells_round"] > 0, fewer, 0)))
    fewer[late] = 1  # its recorded step count lowered: its enclosure does not reach the region in 1 step
    bad = check_cells(checker, growth, arrays | {"cells_steps": fewer}, P, c2)
    assert not bad["ok"] and "not re-proved" in bad["reason"]


@pytest.mark.parametrize("spec", ["power_4d", "tests/user_systems.py:duffing4"])
def test_second_order_enclosures_are_tighter_and_the_checker_rederives_them(spec):
    """On the 4-D systems the second-order form ends narrower than the first-order one, and
    check's own second-order enclosures (`check.Taylor` with `check.taylor2.Quad`) are the engine's up
    to rounding."""
    system = load_system(spec)
    lo, hi, _ = sampled_cells(system, 0.1)
    steps = 60
    w1, w2 = widths(system, lo, hi, steps, order=1), widths(system, lo, hi, steps, order=2)
    assert w2[-1] < 0.97 * w1[-1], (w1[-1], w2[-1])  # the median widest side at j = 60
    last = {}

    def visit(j, idx, L, U, safe, aff):
        last.update(j=j, idx=idx, L=L.numpy(), U=U.numpy())
        return torch.zeros(idx.numel(), dtype=torch.bool)

    Reach(system, order=2).run(lo, hi, steps, visit)
    assert last["j"] == steps
    checker = Checker(system.states, system.f, system.g, P_of(system), [], [])
    (L, U), _, _ = CheckReach(checker, order=2).run(lo.numpy(), hi.numpy(), steps)
    k = last["idx"].numpy()
    width = last["U"] - last["L"]
    assert np.all(np.abs(L[k] - last["L"]) <= 1e-9 * width) and np.all(np.abs(U[k] - last["U"]) <= 1e-9 * width)
