"""Affine arithmetic (`safedoa.affine`, and the checker's own `_Lin`): every set encloses the
exact values it stands for, and it keeps the correlations an interval loses."""
import numpy as np
import pytest
import sympy as sp
import torch

from safedoa.affine import AFFINE, Lin
from safedoa.checker import I, _Lin, _lin_eval
from safedoa.symbolic import FLOAT, evaluate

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
    if not expr.has(sp.tan):  # the checker, like its intervals, has no tan
        own = _lin_eval(expr, {s: _Lin(c[i], g[i], I(rlo[i], rhi[i])) for i, s in enumerate((x, y))}, p)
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
