"""Affine arithmetic: first-order Taylor models of sympy expressions, outward rounded (the
`ops` of `symbolic.evaluate`, as `bounds.INTERVAL` is for intervals).

A value is a batch of sets (`Lin`)

    { c + g . w + r :  w in [-1, 1]^p,  r in [lo, hi] },

c a float, g p float coefficients of the noise symbols w, shared by every value of one
evaluation, and [lo, hi] the remainder. Every operation keeps the part linear in w and bounds
the rest on its argument's own range:

    a + b     = (c_a + c_b) + (g_a + g_b) . w + (r_a + r_b)
    a * b     = c_a c_b + (c_a g_b + c_b g_a) . w
                + (g_a . w)(g_b . w) + [a_lin] r_b + [b] r_a
    phi(a)    = phi(c) + phi'(c) g . w + phi'(c) r + 1/2 phi''(xi) d^2,
                d = a - c in [-R, R] + r,  xi in hull([a], c)  (Taylor, Lagrange remainder)

with R = sum |g| and [a] = c + [-R, R] + r. In a product, (g_a . w)(g_b . w) =
sum_k g_a,k g_b,k w_k^2 + sum_(k != l) ..., w_k^2 in [0, 1], so a square is one-sided:
(g . w)^2 in [0, R^2]. Each coefficient is computed in floats; its rounding error (at most
2^-52 |result| for one operation, gamma_k sums for the rest) goes into the remainder, and the
remainder is rounded outward by one ulp an operation, so every set encloses the exact value.

This is what keeps correlations that a Hessian over a box hull loses: sin(x1 - x3) is
expanded on the range of x1 - x3 (whose generators cancel where x1 and x3 move together), not
on the box hull of x1 and of x3. An operation without a useful expansion at a batch element
(a square root or a logarithm of a range reaching 0, |a| of a range across 0) falls back there
to the interval of its range, with c = 0 and g = 0: sound, only looser.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..base.rounding import TINY, U, sum_bound, ulp
from .bounds import INTERVAL, Interval, half, neg, point


@dataclass
class Lin:
    """A batch of affine sets {c + g . w + r : |w_k| <= 1, r in [lo, hi]}: c, lo, hi (N,),
    g (N, p)."""

    c: torch.Tensor
    g: torch.Tensor
    lo: torch.Tensor
    hi: torch.Tensor
    value: float | None = None  # a constant: c = value everywhere, g = 0

    def radius(self) -> torch.Tensor:
        """R >= sum_k |g_k|: the linear part lies in [c - R, c + R]."""
        return sum_bound(self.g.abs().sum(-1), self.g.shape[-1])

    def range(self) -> Interval:
        """An interval enclosing the set."""
        R = self.radius()
        return sum_out((self.c - R, self.c + R), (self.lo, self.hi), mag=(self.c.abs() + R, 0))

    def linear_range(self) -> Interval:
        """An interval enclosing c + g . w."""
        R = self.radius()
        return sum_out((self.c - R, self.c + R), mag=(self.c.abs() + R, 0))


def sum_out(*terms, mag=(0, 0)) -> Interval:
    """The interval sum of (lo, hi) terms, rounded outward: m float additions of terms whose
    magnitudes add to at most M err by at most m 2^-53 M (`mag`: more magnitude, of terms
    that are themselves computed with one rounding each; NaN becomes -inf / inf)."""
    lo, hi = terms[0]
    mlo, mhi = lo.abs() + mag[0], hi.abs() + mag[0]
    for a, b in terms[1:]:
        lo, hi, mlo, mhi = lo + a, hi + b, mlo + a.abs(), mhi + b.abs()
    k = (len(terms) + 4) * U
    lo, hi = lo - (k * mlo + TINY), hi + (k * mhi + TINY)
    return Interval(torch.nan_to_num(lo, nan=-torch.inf), torch.nan_to_num(hi, nan=torch.inf))


def _with(c, g, err, *parts: Interval) -> Lin:
    """The set c + g . w + (sum of the interval parts) + [-err, err], its remainder rounded
    outward (`sum_out`)."""
    r = sum_out((-err, err), *((p.lo, p.hi) for p in parts))
    return Lin(c, g, r.lo, r.hi)


def _where(mask, a: Lin, b: Lin) -> Lin:
    m = mask.unsqueeze(-1)
    return Lin(torch.where(mask, a.c, b.c), torch.where(m, a.g, b.g), torch.where(mask, a.lo, b.lo),
               torch.where(mask, a.hi, b.hi))


class AffineOps:
    """Affine arithmetic on batches of `Lin` (see the module docstring)."""

    def const(self, value, like: Lin) -> Lin:
        iv = INTERVAL.const(value, Interval(like.c, like.c))  # the constant's float, rounded outward
        c = torch.full_like(like.c, float(value))
        out = _with(c, torch.zeros_like(like.g), torch.zeros_like(c), Interval(*ulp(iv.lo - c, iv.hi - c)))
        out.value = float(value)
        return out

    def interval(self, iv: Interval, like: Lin) -> Lin:
        """The interval iv as a set with no linear part."""
        z = torch.zeros_like(like.c)
        return Lin(z, torch.zeros_like(like.g), torch.nan_to_num(iv.lo, nan=-torch.inf),
                   torch.nan_to_num(iv.hi, nan=torch.inf))

    def add(self, a: Lin, b: Lin) -> Lin:
        p = a.g.shape[-1]
        c, g = a.c + b.c, a.g + b.g
        err = sum_bound(U * (c.abs() + g.abs().sum(-1)), p)
        return _with(c, g, err, Interval(a.lo, a.hi), Interval(b.lo, b.hi))

    def mul(self, a: Lin, b: Lin) -> Lin:
        if b.value is not None:
            a, b = b, a
        if a.value is not None:  # a constant K in v + [a.lo, a.hi]: K b = v b + (K - v) b
            return self._scale(a, b)
        p = a.g.shape[-1]
        c = a.c * b.c
        g = a.c.unsqueeze(-1) * b.g + b.c.unsqueeze(-1) * a.g
        err = sum_bound(U * c.abs() + 4 * U * (a.c.abs().unsqueeze(-1) * b.g.abs()
                                          + b.c.abs().unsqueeze(-1) * a.g.abs()).sum(-1), p)
        Ra, Rb = a.radius(), b.radius()
        RR = sum_bound(Ra * Rb, p)
        slack = sum_bound((2 * p + 8) * U * RR, p)  # the rounding of the sums below (each term <= RR)
        if a is b:  # (g . w)^2 in [0, R^2]
            quad = Interval(torch.zeros_like(c), RR)
        else:
            pr = a.g * b.g
            off = RR - pr.abs().sum(-1)  # >= sum over k != l of |g_a,k g_b,l|
            quad = Interval(pr.clamp(max=0).sum(-1) - off - slack, pr.clamp(min=0).sum(-1) + off + slack)
        rest = INTERVAL.add(INTERVAL.mul(a.linear_range(), Interval(b.lo, b.hi)),
                            INTERVAL.mul(b.range(), Interval(a.lo, a.hi)))
        return _with(c, g, err, quad, rest)

    def _scale(self, k: Lin, b: Lin) -> Lin:
        v = k.value
        c, g = v * b.c, v * b.g
        err = sum_bound(U * (c.abs() + g.abs().sum(-1)), b.g.shape[-1])
        vr = Interval(v * b.lo, v * b.hi) if v >= 0 else Interval(v * b.hi, v * b.lo)
        vr = Interval(vr.lo - (U * vr.lo.abs() + TINY), vr.hi + (U * vr.hi.abs() + TINY))
        return _with(c, g, err, vr, INTERVAL.mul(Interval(k.lo, k.hi), b.range()))

    def _phi(self, a: Lin, f0: Interval, f1: Interval, f2, phi) -> Lin:
        """phi(a) from enclosures f0 of phi(c) and f1 of phi'(c), f2 (a function of an
        interval) the interval extension of phi'' and phi that of phi (the fallback where the
        expansion is not finite); see the module docstring."""
        p = a.g.shape[-1]
        rng = a.range()
        c0 = (f0.lo + f0.hi) / 2
        e0 = sum_bound(torch.maximum(f0.hi - c0, c0 - f0.lo), 1)
        m1 = (f1.lo + f1.hi) / 2
        r1 = sum_bound(torch.maximum(f1.hi - m1, m1 - f1.lo), 1)
        g = m1.unsqueeze(-1) * a.g
        R = a.radius()
        err = sum_bound(e0 + r1 * R + U * g.abs().sum(-1), p)
        D = sum_bound(R + torch.maximum(a.lo.abs(), a.hi.abs()), 1)  # |d| <= D
        # xi lies between c and x: in the hull of the range and c (c may lie outside the range
        # where the remainder does not contain 0)
        hull = Interval(torch.minimum(rng.lo, a.c), torch.maximum(rng.hi, a.c))
        second = half(INTERVAL.mul(f2(hull), Interval(torch.zeros_like(D), sum_bound(D * D, 1))))
        out = _with(c0, g, err, INTERVAL.mul(f1, Interval(a.lo, a.hi)), second)
        bad = ~(torch.isfinite(out.lo) & torch.isfinite(out.hi) & torch.isfinite(c0) & torch.isfinite(g).all(-1))
        return _where(bad, self.interval(phi(rng), a), out) if bad.any() else out

    def pow_int(self, a: Lin, k: int) -> Lin:
        if k == 0:
            return self.const(1.0, a)
        if k == 1:
            return a
        if k == 2:
            return self.mul(a, a)
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.pow_int(pc, k), I.mul(I.const(float(k), pc), I.pow_int(pc, k - 1)),
                         lambda r: I.mul(I.const(float(k * (k - 1)), r), I.pow_int(r, k - 2)),
                         lambda r: I.pow_int(r, k))

    def sqrt(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        s = I.sqrt(pc)
        return self._phi(a, s, I.mul(I.const(0.5, pc), I.recip(s)),
                         lambda r: I.mul(I.const(-0.25, r), I.recip(I.pow_int(I.sqrt(r), 3))), I.sqrt)

    def sin(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.sin(pc), I.cos(pc), lambda r: neg(I.sin(r)), I.sin)

    def cos(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.cos(pc), neg(I.sin(pc)), lambda r: neg(I.cos(r)), I.cos)

    def tan(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        sec2 = lambda t: I.add(I.const(1.0, t), I.pow_int(t, 2))  # noqa: E731
        return self._phi(a, I.tan(pc), sec2(I.tan(pc)),
                         lambda r: I.mul(I.const(2.0, r), I.mul(I.tan(r), sec2(I.tan(r)))), I.tan)

    def exp(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        e = I.exp(pc)
        return self._phi(a, e, e, I.exp, I.exp)

    def log(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.log(pc), I.recip(pc), lambda r: neg(I.recip(I.pow_int(r, 2))), I.log)

    def tanh(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        sech2 = lambda t: I.add(I.const(1.0, t), neg(I.pow_int(t, 2)))  # noqa: E731
        t = I.tanh(pc)
        return self._phi(a, t, sech2(t),
                         lambda r: I.mul(I.const(-2.0, r), I.mul(I.tanh(r), sech2(I.tanh(r)))), I.tanh)

    def atan(self, a: Lin) -> Lin:
        I, pc = INTERVAL, point(a.c)
        den = lambda x: I.add(I.const(1.0, x), I.pow_int(x, 2))  # noqa: E731
        return self._phi(a, I.atan(pc), I.recip(den(pc)),
                         lambda r: I.mul(I.const(-2.0, r), I.mul(r, I.recip(I.pow_int(den(r), 2)))), I.atan)

    def abs(self, a: Lin) -> Lin:
        rng = a.range()
        neg = self.mul(self.const(-1.0, a), a)
        out = _where(rng.hi <= 0, neg, a)
        across = (rng.lo < 0) & (rng.hi > 0) | ~(torch.isfinite(rng.lo) & torch.isfinite(rng.hi))
        return _where(across, self.interval(INTERVAL.abs(rng), a), out) if across.any() else out


AFFINE = AffineOps()
