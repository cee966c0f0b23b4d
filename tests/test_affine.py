"""Affine arithmetic (`safedoa.enclosures.affine`, and the checker's own `check.affine.Lin`) and second-order Taylor
models (`safedoa.enclosures.taylor2`, the checker's `check.taylor2.Quad`): every set encloses the exact values it
stands for, and it keeps the correlations an interval loses."""
import numpy as np
import pytest
import sympy as sp
import torch

from safedoa.check.affine import Lin as OwnLin
from safedoa.check.affine import lin_eval
from safedoa.check.intervals import I
from safedoa.check.taylor2 import Quad as OwnQuad
from safedoa.check.taylor2 import quad_eval
from safedoa.enclosures.affine import AFFINE, Lin
from safedoa.enclosures.taylor2 import SECOND_ORDER, Quad
from safedoa.problem.symbolic import FLOAT, evaluate

x, y = sp.symbols("x y")
EXPRS = [x * y - 3 * x**2, sp.sin(x - y) * y, sp.cos(2 * x) + x**3, sp.exp(x) * sp.tanh(y), sp.atan(x * y),
         sp.log(x + 5), sp.sqrt(y + 4), 1 / (x + 4), sp.Abs(x - y), sp.tan(x / 3), (x + y) ** -2 + x**5]


def _sets(seed, N=64, p=3):
    """Affine sets of x and y sharing p noise symbols; remainders [lo, hi] small, half of them
    away from 0 (so that c lies outside the set's range)."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1.5, 1.5, (2, N))
    g = rng.uniform(-0.3, 0.3, (2, N, p))
    r = rng.uniform(0, 1e-3, (2, N))
    lo, hi = -r, r.copy()
    lo[:, : N // 2], hi[:, : N // 2] = 0.2 + r[:, : N // 2], 0.3 + r[:, : N // 2]
    lo[0, : N // 4], hi[0, : N // 4] = -hi[0, : N // 4], -lo[0, : N // 4]
    g[:, : N // 2] *= 0.1
    return c, g, lo, hi


@pytest.mark.parametrize("expr", EXPRS, ids=str)
def test_sets_enclose_sampled_values(expr):
    c, g, rlo, rhi = _sets(0)
    N, p = c.shape[1], g.shape[2]
    t = {s: Lin(torch.from_numpy(c[i]), torch.from_numpy(g[i]), torch.from_numpy(rlo[i]), torch.from_numpy(rhi[i]))
         for i, s in enumerate((x, y))}
    out = evaluate(expr, t, AFFINE, like=t[x])
    sets = {"engine": (out.c.numpy(), out.g.numpy(), out.lo.numpy(), out.hi.numpy())}
    own = lin_eval(expr, {s: OwnLin(c[i], g[i], I(rlo[i], rhi[i])) for i, s in enumerate((x, y))}, p)
    sets["checker"] = (own.c, own.g, own.r.lo, own.r.hi)
    rng = np.random.default_rng(1)
    for _ in range(200):
        w = rng.uniform(-1, 1, (N, p))
        w[: N // 4] = np.sign(w[: N // 4])  # vertices too
        e = rlo + rng.uniform(0, 1, (2, N)) * (rhi - rlo)
        e[:, ::7] = np.where(rng.uniform(size=(2, N)) < 0.5, rlo, rhi)[:, ::7]  # the ends too
        vals = np.array([float(evaluate(expr, {x: c[0, n] + g[0, n] @ w[n] + e[0, n],
                                               y: c[1, n] + g[1, n] @ w[n] + e[1, n]}, FLOAT)) for n in range(N)])
        fine = np.isfinite(vals)
        for name, (cc, gg, lo, hi) in sets.items():
            lin = cc + (gg * w).sum(-1)
            assert np.all(vals[fine] >= lin[fine] + lo[fine]), (name, expr)
            assert np.all(vals[fine] <= lin[fine] + hi[fine]), (name, expr)


def test_correlation_is_kept():
    """sin(x - y) with x and y moving together: the affine set is the point sin(c_x - c_y)
    up to rounding, where the interval of x - y would be as wide as both."""
    g = torch.tensor([[0.4, 0.2]], dtype=torch.float64)
    z = torch.zeros(1, dtype=torch.float64)
    a = Lin(torch.tensor([0.3], dtype=torch.float64), g, z, z)
    b = Lin(torch.tensor([0.1], dtype=torch.float64), g.clone(), z, z)
    s = AFFINE.sin(AFFINE.add(a, AFFINE.mul(AFFINE.const(-1.0, b), b)))
    assert float(s.g.abs().max()) < 1e-15 and float(s.hi - s.lo) < 1e-12
    assert abs(float(s.c) - np.sin(0.2)) < 1e-12
    sq = AFFINE.mul(a, a)  # a square is one-sided: (g . w)^2 >= 0
    assert float(sq.lo) >= -1e-12 and float(sq.hi) <= 0.6**2 + 1e-12


def _quads(seed, m=2):
    """Second-order sets of x and y: the affine sets of `_sets` with symmetric quadratic
    parts in the first m noise symbols."""
    c, g, lo, hi = _sets(seed)
    H = np.random.default_rng(seed + 7).uniform(-0.1, 0.1, (2, c.shape[1], m, m))
    return c, g, (H + np.swapaxes(H, -1, -2)) / 2, lo, hi


@pytest.mark.parametrize("expr", EXPRS, ids=str)
def test_second_order_sets_enclose_sampled_values(expr):
    """`safedoa.enclosures.taylor2` and the checker's own `Quad`: c + g . w + u^T H u + r holds the
    value at every sampled w (u its first m symbols) and remainder point."""
    c, g, H, rlo, rhi = _quads(0)
    N, p, m = c.shape[1], g.shape[2], H.shape[-1]
    T = lambda a: torch.from_numpy(a)  # noqa: E731
    t = {s: Quad(T(c[i]), T(g[i]), T(H[i]), T(rlo[i]), T(rhi[i])) for i, s in enumerate((x, y))}
    out = evaluate(expr, t, SECOND_ORDER, like=t[x])
    sets = {"engine": (out.c.numpy(), out.g.numpy(), out.H.numpy(), out.lo.numpy(), out.hi.numpy())}
    own = quad_eval(expr, {s: OwnQuad(c[i], g[i], H[i], I(rlo[i], rhi[i])) for i, s in enumerate((x, y))}, p, m)
    sets["checker"] = (own.c, own.g, own.H, own.r.lo, own.r.hi)
    rng = np.random.default_rng(1)
    quad = lambda HH, u: np.einsum("...i,...ij,...j->...", u, HH, u)  # noqa: E731
    for _ in range(200):
        w = rng.uniform(-1, 1, (N, p))
        w[: N // 4] = np.sign(w[: N // 4])
        e = rlo + rng.uniform(0, 1, (2, N)) * (rhi - rlo)
        e[:, ::7] = np.where(rng.uniform(size=(2, N)) < 0.5, rlo, rhi)[:, ::7]
        u = w[:, :m]
        xv = [c[i] + (g[i] * w).sum(-1) + quad(H[i], u) + e[i] for i in range(2)]
        vals = np.array([float(evaluate(expr, {x: xv[0][n], y: xv[1][n]}, FLOAT)) for n in range(N)])
        fine = np.isfinite(vals)
        for name, (cc, gg, HH, lo, hi) in sets.items():
            poly = cc + (gg * w).sum(-1) + quad(HH, u)
            assert np.all(vals[fine] >= poly[fine] + lo[fine]), (name, expr)
            assert np.all(vals[fine] <= poly[fine] + hi[fine]), (name, expr)


def test_second_order_keeps_the_square_of_a_sum():
    """(a + b)^2 with a, b linear in u: exactly a quadratic form in u, so the remainder is
    rounding only, where first order leaves a remainder as wide as the square itself."""
    z = torch.zeros(1, dtype=torch.float64)
    g = torch.tensor([[0.3, -0.2, 0.1]], dtype=torch.float64)
    a = Quad(torch.tensor([0.5], dtype=torch.float64), g, torch.zeros(1, 3, 3, dtype=torch.float64), z, z)
    sq = SECOND_ORDER.pow_int(a, 2)
    assert float(sq.hi - sq.lo) < 1e-14
    assert torch.allclose(sq.H[0], g[0][:, None] * g[0][None, :])
    first = AFFINE.pow_int(Lin(a.c, g, z, z), 2)
    assert float(first.hi - first.lo) > 0.3**2


def test_the_checkers_interval_product_rounds_outward_keeps_nan_and_takes_0_times_inf_as_0():
    """The checker's interval product `I * I`: it encloses sampled products and lies strictly
    outside the float products of the ends (rounded outward); a NaN end gives NaN (it never
    proves anything); 0 times an infinite end counts as 0."""
    rng = np.random.default_rng(0)
    lo = rng.normal(size=(2, 2000)) * 10.0 ** rng.integers(-6, 6, (2, 2000))
    hi = lo + np.abs(rng.normal(size=(2, 2000))) * 10.0 ** rng.integers(-6, 6, (2, 2000))
    p = I(lo[0], hi[0]) * I(lo[1], hi[1])
    t = rng.random((2, 50, 2000))
    pts = lo[:, None] + (hi - lo)[:, None] * t
    prod = pts[0] * pts[1]
    assert (p.lo <= prod).all() and (prod <= p.hi).all()
    ends = np.stack([lo[0] * lo[1], lo[0] * hi[1], hi[0] * lo[1], hi[0] * hi[1]])
    assert (p.lo < ends.min(0)).all() and (p.hi > ends.max(0)).all()
    inf, nan = np.inf, np.nan
    z = I(np.array([0.0, 0.0, nan, 1.0]), np.array([0.0, 1.0, 1.0, 2.0])) \
        * I(np.array([-inf, inf, 0.0, -inf]), np.array([inf, inf, 1.0, inf]))
    assert z.lo[0] < 0 < z.hi[0] < 1e-300  # [0, 0] [-inf, inf]: 0
    assert z.lo[1] < 0 and z.hi[1] == inf  # [0, 1] [inf, inf]: [0, inf]
    assert np.isnan(z.lo[2]) and np.isnan(z.hi[2])
    assert z.lo[3] == -inf and z.hi[3] == inf
