"""Second-order Taylor models of sympy expressions, outward rounded (the `ops` of
`symbolic.evaluate`, as `affine.AFFINE` is for first order).

A value is a batch of sets (`Quad`)

    { c + g . w + u^T H u + r :  w in [-1, 1]^p,  r in [lo, hi] },

u = (w_1, ..., w_m) the first m noise symbols (those a growth carries from step to step) and
H a symmetric m x m matrix. Every operation keeps the terms of degree at most two in u and
the terms of degree one in the other symbols, and bounds the rest on its own range:

    a + b   = (c_a + c_b) + (g_a + g_b) . w + u^T (H_a + H_b) u + (r_a + r_b)
    a * b   = c_a c_b + (c_a g_b + c_b g_a) . w
              + u^T (c_a H_b + c_b H_a + (g_a,u g_b,u^T + g_b,u g_a,u^T) / 2) u
              + [(g_a . w)(g_b . w) - (g_a,u . u)(g_b,u . u)]
              + [l_a + q_a] [q_b] + [q_a] [l_b] + [a - r_a] [r_b] + [b] [r_a]
    phi(a)  = phi(c) + phi'(c) d + phi''(c) / 2 d^2 + phi'''(xi) / 6 [d]^3,
              d = a - c (d and d^2 by the rules above),  xi in hull([a], c),

l = g . w and q = u^T H u, with [q] over the cube: the diagonal terms H_ii u_i^2 lie in
[min(H_ii, 0), max(H_ii, 0)] and the others in +-|H_ij|. Where a first-order model leaves
the products of its noise symbols in the remainder, O(rho^2) in the size rho of the
coefficients, this one leaves O(rho^3) there (and the products with symbols past m, which a
growth renews at every step). tan, tanh, atan and |a| have no second-order rule: they are
taken in first order (`affine.AFFINE`, the quadratic part moved into the remainder), and so
is every batch element where an expansion is not finite. Rounding is treated as in
`safedoa.enclosures.affine`: each coefficient's float error bound goes into the remainder, and the
remainder is rounded outward.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..base.rounding import U, sum_bound, ulp
from .affine import AFFINE, Lin, sum_out
from .bounds import INTERVAL, Interval, half, neg, point


def quad_range(H: torch.Tensor) -> Interval:
    """An interval enclosing u^T H u over u in [-1, 1]^m, for a batch (N, m, m) of symmetric
    H (NaN: the whole line)."""
    m = H.shape[-1]
    d = torch.diagonal(H, dim1=-2, dim2=-1)
    mag = H.abs().sum((-2, -1))
    off = mag - d.abs().sum(-1)
    slack = sum_bound((2 * m * m + 8) * U * mag, m * m)
    lo = d.clamp(max=0).sum(-1) - off - slack
    hi = d.clamp(min=0).sum(-1) + off + slack
    return Interval(torch.nan_to_num(lo, nan=-torch.inf), torch.nan_to_num(hi, nan=torch.inf))


@dataclass
class Quad:
    """A batch of second-order sets {c + g . w + u^T H u + r}: c, lo, hi (N,), g (N, p),
    H (N, m, m)."""

    c: torch.Tensor
    g: torch.Tensor
    H: torch.Tensor
    lo: torch.Tensor
    hi: torch.Tensor
    value: float | None = None  # a constant: c = value everywhere, g = 0, H = 0

    def radius(self) -> torch.Tensor:
        """R >= sum_k |g_k|."""
        return sum_bound(self.g.abs().sum(-1), self.g.shape[-1])

    def poly_range(self) -> Interval:
        """An interval enclosing c + g . w + u^T H u."""
        R, q = self.radius(), quad_range(self.H)
        return sum_out((self.c - R, self.c + R), (q.lo, q.hi), mag=(self.c.abs() + R, 0))

    def range(self) -> Interval:
        """An interval enclosing the set."""
        R, q = self.radius(), quad_range(self.H)
        return sum_out((self.c - R, self.c + R), (q.lo, q.hi), (self.lo, self.hi), mag=(self.c.abs() + R, 0))

    def first_order(self) -> Lin:
        """The same set as a first-order model: u^T H u moved into the remainder."""
        q = quad_range(self.H)
        r = sum_out((self.lo, self.hi), (q.lo, q.hi))
        return Lin(self.c, self.g, r.lo, r.hi)


def _with(c, g, H, err, *parts: Interval) -> Quad:
    """c + g . w + u^T H u + (the interval parts) + [-err, err], rounded outward."""
    r = sum_out((-err, err), *((p.lo, p.hi) for p in parts))
    return Quad(c, g, H, r.lo, r.hi)


def _where(mask, a: Quad, b: Quad) -> Quad:
    m1, m2 = mask.unsqueeze(-1), mask[:, None, None]
    return Quad(torch.where(mask, a.c, b.c), torch.where(m1, a.g, b.g), torch.where(m2, a.H, b.H),
                torch.where(mask, a.lo, b.lo), torch.where(mask, a.hi, b.hi))


def _of_lin(v: Lin, like: Quad) -> Quad:
    return Quad(v.c, v.g, torch.zeros_like(like.H), v.lo, v.hi, v.value)


def _products(ga, gb, same: bool) -> Interval:
    """An interval enclosing sum_(k, l) ga_k gb_l w_k w_l over the cube (w_k^2 in [0, 1]:
    a square is one-sided)."""
    p = ga.shape[-1]
    RR = sum_bound(sum_bound(ga.abs().sum(-1), p) * sum_bound(gb.abs().sum(-1), p), p)
    if same:
        return Interval(torch.zeros_like(RR), RR)
    slack = sum_bound((2 * p + 8) * U * RR, p)
    pr = ga * gb
    off = RR - pr.abs().sum(-1)  # >= the sum over k != l of |ga_k gb_l|
    return Interval(pr.clamp(max=0).sum(-1) - off - slack, pr.clamp(min=0).sum(-1) + off + slack)


class SecondOrderOps:
    """Second-order Taylor arithmetic on batches of `Quad` (see the module docstring)."""

    def const(self, value, like: Quad) -> Quad:
        iv = INTERVAL.const(value, Interval(like.c, like.c))
        c = torch.full_like(like.c, float(value))
        out = _with(c, torch.zeros_like(like.g), torch.zeros_like(like.H), torch.zeros_like(c),
                    Interval(*ulp(iv.lo - c, iv.hi - c)))
        out.value = float(value)
        return out

    def interval(self, iv: Interval, like: Quad) -> Quad:
        z = torch.zeros_like(like.c)
        return Quad(z, torch.zeros_like(like.g), torch.zeros_like(like.H), torch.nan_to_num(iv.lo, nan=-torch.inf),
                    torch.nan_to_num(iv.hi, nan=torch.inf))

    def add(self, a: Quad, b: Quad) -> Quad:
        k = a.g.shape[-1] + a.H.shape[-1] ** 2
        c, g, H = a.c + b.c, a.g + b.g, a.H + b.H
        err = sum_bound(U * (c.abs() + g.abs().sum(-1) + H.abs().sum((-2, -1))), k)
        return _with(c, g, H, err, Interval(a.lo, a.hi), Interval(b.lo, b.hi))

    def scale(self, k: torch.Tensor, dev: Interval, b: Quad) -> Quad:
        """K b for a number K in k + dev (k a float per batch element): k b in floats, and
        dev [b] in the remainder."""
        n = b.g.shape[-1] + b.H.shape[-1] ** 2
        c, g, H = k * b.c, k.unsqueeze(-1) * b.g, k[:, None, None] * b.H
        err = sum_bound(U * (c.abs() + g.abs().sum(-1) + H.abs().sum((-2, -1))), n)
        lo, hi = torch.minimum(k * b.lo, k * b.hi), torch.maximum(k * b.lo, k * b.hi)
        kr = Interval(lo - (U * lo.abs() + 1e-300), hi + (U * hi.abs() + 1e-300))
        return _with(c, g, H, err, kr, INTERVAL.mul(dev, b.range()))

    def mul(self, a: Quad, b: Quad) -> Quad:
        if b.value is not None:
            a, b = b, a
        if a.value is not None:
            k = torch.full_like(b.c, a.value)
            return self.scale(k, Interval(a.lo, a.hi), b)
        p, m = a.g.shape[-1], a.H.shape[-1]
        c = a.c * b.c
        g = a.c.unsqueeze(-1) * b.g + b.c.unsqueeze(-1) * a.g
        ua, ub = a.g[..., :m], b.g[..., :m]
        outer = ua.unsqueeze(-1) * ub.unsqueeze(-2)
        H = a.c[:, None, None] * b.H + b.c[:, None, None] * a.H + (outer + outer.transpose(-1, -2)) / 2
        eH = 5 * U * (a.c.abs()[:, None, None] * b.H.abs() + b.c.abs()[:, None, None] * a.H.abs()
                       + outer.abs()).sum((-2, -1))
        err = sum_bound(U * c.abs() + 4 * U * (a.c.abs().unsqueeze(-1) * b.g.abs()
                                          + b.c.abs().unsqueeze(-1) * a.g.abs()).sum(-1) + eH, p + m * m)
        # (g_a . w)(g_b . w) less its terms in u alone: the u-w cross terms and the w-w terms
        same = a is b
        ww = _products(a.g[..., m:], b.g[..., m:], same)
        uw = sum_bound(sum_bound(ua.abs().sum(-1), m) * sum_bound(b.g[..., m:].abs().sum(-1), p)
                 + sum_bound(a.g[..., m:].abs().sum(-1), p) * sum_bound(ub.abs().sum(-1), m), 2)
        cross = Interval(ww.lo - sum_bound(uw, 1), ww.hi + sum_bound(uw, 1))
        la, lb = Interval(-a.radius(), a.radius()), Interval(-b.radius(), b.radius())
        qa, qb = quad_range(a.H), quad_range(b.H)
        high = INTERVAL.add(INTERVAL.mul(INTERVAL.add(la, qa), qb), INTERVAL.mul(qa, lb))
        rest = INTERVAL.add(INTERVAL.mul(a.poly_range(), Interval(b.lo, b.hi)),
                            INTERVAL.mul(b.range(), Interval(a.lo, a.hi)))
        return _with(c, g, H, err, cross, high, rest)

    def _phi(self, a: Quad, f0: Interval, f1: Interval, f2: Interval, f3, phi) -> Quad:
        """phi(a) from enclosures f0, f1, f2 of phi, phi', phi'' at c, f3 (a function of an
        interval) the interval extension of phi''' and phi that of phi (the fallback where
        the expansion is not finite)."""
        rng = a.range()
        d = Quad(torch.zeros_like(a.c), a.g, a.H, a.lo, a.hi)  # a - c, exactly
        d2 = self.mul(d, d)

        def mid_dev(f: Interval):
            m = (f.lo + f.hi) / 2
            return m, Interval(*ulp(f.lo - m, f.hi - m))

        c0, e0 = mid_dev(f0)
        m1, dev1 = mid_dev(f1)
        m2, dev2 = mid_dev(half(f2))
        s = self.add(self.scale(m1, dev1, d), self.scale(m2, dev2, d2))
        hull = Interval(torch.minimum(rng.lo, a.c), torch.maximum(rng.hi, a.c))
        t3 = INTERVAL.mul(f3(hull), INTERVAL.pow_int(d.range(), 3))
        t3 = Interval(*ulp(t3.lo / 6, t3.hi / 6))
        c = c0 + s.c
        k = a.g.shape[-1] + a.H.shape[-1] ** 2
        err = sum_bound(U * (c.abs()), k)
        out = _with(c, s.g, s.H, err, Interval(s.lo, s.hi), e0, t3)
        bad = ~(torch.isfinite(out.lo) & torch.isfinite(out.hi) & torch.isfinite(c)
                & torch.isfinite(out.g).all(-1) & torch.isfinite(out.H).all(-1).all(-1))
        return _where(bad, self.interval(phi(rng), a), out) if bad.any() else out

    def pow_int(self, a: Quad, k: int) -> Quad:
        if k == 0:
            return self.const(1.0, a)
        if k == 1:
            return a
        if k == 2:
            return self.mul(a, a)
        I, pc = INTERVAL, point(a.c)
        K = lambda v, r: I.const(float(v), r)  # noqa: E731
        return self._phi(a, I.pow_int(pc, k), I.mul(K(k, pc), I.pow_int(pc, k - 1)),
                         I.mul(K(k * (k - 1), pc), I.pow_int(pc, k - 2)),
                         lambda r: I.mul(K(k * (k - 1) * (k - 2), r), I.pow_int(r, k - 3)),
                         lambda r: I.pow_int(r, k))

    def sqrt(self, a: Quad) -> Quad:
        I, pc = INTERVAL, point(a.c)
        s = I.sqrt(pc)
        return self._phi(a, s, I.mul(I.const(0.5, pc), I.recip(s)),
                         I.mul(I.const(-0.25, pc), I.recip(I.pow_int(s, 3))),
                         lambda r: I.mul(I.const(0.375, r), I.recip(I.pow_int(I.sqrt(r), 5))), I.sqrt)

    def sin(self, a: Quad) -> Quad:
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.sin(pc), I.cos(pc), neg(I.sin(pc)), lambda r: neg(I.cos(r)), I.sin)

    def cos(self, a: Quad) -> Quad:
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.cos(pc), neg(I.sin(pc)), neg(I.cos(pc)), I.sin, I.cos)

    def exp(self, a: Quad) -> Quad:
        I, pc = INTERVAL, point(a.c)
        e = I.exp(pc)
        return self._phi(a, e, e, e, I.exp, I.exp)

    def log(self, a: Quad) -> Quad:
        I, pc = INTERVAL, point(a.c)
        return self._phi(a, I.log(pc), I.recip(pc), neg(I.recip(I.pow_int(pc, 2))),
                         lambda r: I.mul(I.const(2.0, r), I.recip(I.pow_int(r, 3))), I.log)

    def _first(self, name: str, a: Quad) -> Quad:
        return _of_lin(getattr(AFFINE, name)(a.first_order()), a)

    def tan(self, a: Quad) -> Quad:
        return self._first("tan", a)

    def tanh(self, a: Quad) -> Quad:
        return self._first("tanh", a)

    def atan(self, a: Quad) -> Quad:
        return self._first("atan", a)

    def abs(self, a: Quad) -> Quad:
        return self._first("abs", a)


SECOND_ORDER = SecondOrderOps()
