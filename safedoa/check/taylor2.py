"""The checker's own second-order arithmetic: values c + g . w + u^T H u + r, u the first m
noise symbols. The engine's twin is `safedoa.enclosures.taylor2`; tanh, atan, tan and Abs fall back to first
order (`affine.lin_fn`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .affine import Lin, lin_fn
from .intervals import EPS, I, centre_radius, compile_expr, cst, dn, ub, up


def cube_quadratic(H) -> I:
    """Own interval of u^T H u over the cube [-1, 1]^m, H a stack (N, m, m) of symmetric
    matrices: H_ii u_i^2 in [min(H_ii, 0), max(H_ii, 0)], the other terms in +-|H_ij|."""
    m = H.shape[-1]
    d = np.diagonal(H, axis1=-2, axis2=-1)
    mag = np.abs(H).sum((-2, -1))
    off = mag - np.abs(d).sum(-1)
    s = ub((2 * m * m + 8) * EPS * mag, m * m)
    return I(np.minimum(d, 0).sum(-1) - off - s, np.maximum(d, 0).sum(-1) + off + s)


@dataclass
class Quad:
    """An own second-order value {c + g . w + u^T H u + r : |w_k| <= 1, r in [r.lo, r.hi]},
    u the first m symbols of w (the mathematics of `safedoa.enclosures.taylor2`, written again over `I`
    and numpy)."""

    c: np.ndarray
    g: np.ndarray
    H: np.ndarray
    r: I

    def rad(self):
        return ub(np.abs(self.g).sum(-1), self.g.shape[-1])

    def poly(self) -> I:
        R = self.rad()
        return I(dn(self.c - R, 2), up(self.c + R, 2)) + cube_quadratic(self.H)

    def range(self) -> I:
        return self.poly() + self.r

    def _n(self):
        return self.g.shape[-1] + self.H.shape[-1] ** 2

    def __add__(self, o):
        c, g, H = self.c + o.c, self.g + o.g, self.H + o.H
        e = ub(EPS * (np.abs(c) + np.abs(g).sum(-1) + np.abs(H).sum((-2, -1))), self._n())
        return Quad(c, g, H, self.r + o.r + I(-e, e))

    def scale(self, k: I):
        """k self for an interval k: about its centre, the rest on the range."""
        m, rr = centre_radius(k.lo, k.hi, 1)
        c, g, H = m * self.c, m[:, None] * self.g, m[:, None, None] * self.H
        e = ub(EPS * (np.abs(c) + np.abs(g).sum(-1) + np.abs(H).sum((-2, -1))), self._n())
        return Quad(c, g, H, I(m, m) * self.r + I(-rr, rr) * self.range() + I(-e, e))

    def __mul__(self, o):
        p, m = self.g.shape[-1], self.H.shape[-1]
        ca, cb = self.c, o.c
        ga, gb, wa, wb = self.g[..., :m], o.g[..., :m], self.g[..., m:], o.g[..., m:]
        c = ca * cb
        g = ca[:, None] * o.g + cb[:, None] * self.g
        uu = ga[:, :, None] * gb[:, None, :]
        H = ca[:, None, None] * o.H + cb[:, None, None] * self.H + (uu + np.swapaxes(uu, 1, 2)) / 2
        e = ub(EPS * np.abs(c)
                + 4 * EPS * (np.abs(ca)[:, None] * np.abs(o.g) + np.abs(cb)[:, None] * np.abs(self.g)).sum(-1)
                + 5 * EPS * (np.abs(ca)[:, None, None] * np.abs(o.H) + np.abs(cb)[:, None, None] * np.abs(self.H)
                              + np.abs(uu)).sum((-2, -1)), self._n())
        Rw = [ub(np.abs(v).sum(-1), p) for v in (wa, wb)]
        Ru = [ub(np.abs(v).sum(-1), m) for v in (ga, gb)]
        RR = ub(Rw[0] * Rw[1], p)
        if o is self:  # (g_w . w)^2 in [0, R^2]
            ww = I(np.zeros_like(c), RR)
        else:
            pr = wa * wb
            off, slack = RR - np.abs(pr).sum(-1), ub((2 * p + 8) * EPS * RR, p)
            ww = I(np.minimum(pr, 0).sum(-1) - off - slack, np.maximum(pr, 0).sum(-1) + off + slack)
        uw = ub(Ru[0] * Rw[1] + Rw[0] * Ru[1], 2)
        la, lb = I(-self.rad(), self.rad()), I(-o.rad(), o.rad())
        qa, qb = cube_quadratic(self.H), cube_quadratic(o.H)
        rest = ww + I(-uw, uw) + (la + qa) * qb + qa * lb + self.poly() * o.r + o.range() * self.r
        return Quad(c, g, H, rest + I(-e, e))

    def where(self, mask, o):
        return Quad(np.where(mask, self.c, o.c), np.where(mask[:, None], self.g, o.g),
                     np.where(mask[:, None, None], self.H, o.H),
                     I(np.where(mask, self.r.lo, o.r.lo), np.where(mask, self.r.hi, o.r.hi)))

    def first(self) -> Lin:
        return Lin(self.c, self.g, self.r + cube_quadratic(self.H))

    @staticmethod
    def of(v: Lin, m):
        return Quad(v.c, v.g, np.zeros(v.c.shape + (m, m)), v.r)

    def phi(self, f0: I, f1: I, f2: I, f3, fn):
        """fn(self) by Taylor to second order about c with the third-order Lagrange
        remainder f3(hull) [d]^3 / 6: f0, f1, f2 enclose fn, fn', fn'' at c, f3(J) encloses
        fn''' on J, and fn(J) is the fallback."""
        m, rng = self.H.shape[-1], self.range()
        d = Quad(np.zeros_like(self.c), self.g, self.H, self.r)
        s = d.scale(f1) + (d * d).scale(I(f2.lo / 2, f2.hi / 2))
        c0, e0 = centre_radius(f0.lo, f0.hi, 1)
        c = c0 + s.c
        e = ub(EPS * np.abs(c), 1)
        with np.errstate(invalid="ignore", over="ignore"):
            hull = I(np.minimum(rng.lo, self.c), np.maximum(rng.hi, self.c))
            t = f3(hull) * d.range().power(3)
            E = ub(e0 + e, 1)
            out = Quad(c, s.g, s.H, s.r + I(dn(t.lo / 6), up(t.hi / 6)) + I(-E, E))
        ok = np.isfinite(out.r.lo) & np.isfinite(out.r.hi) & np.isfinite(c) & np.isfinite(s.g).all(-1) \
            & np.isfinite(s.H).all((-2, -1))
        return out if ok.all() else out.where(ok, Quad.of(Lin.of(fn(rng), self.g.shape[-1]), m))


def _quad_fn(name: str, a: Quad) -> Quad:
    """Own second-order sqrt, exp, log, sin and cos; tanh, atan, tan and Abs in first order
    (`lin_fn`)."""
    shape, pc = a.c.shape, I(a.c, a.c)
    if name == "sqrt":
        s = pc.mono(np.sqrt)
        return a.phi(s, cst(0.5, shape) * s.recip(), cst(-0.25, shape) * s.power(3).recip(),
                     lambda J: cst(0.375, J.lo.shape) * J.mono(np.sqrt).power(5).recip(), lambda J: J.mono(np.sqrt))
    if name == "exp":
        e = pc.mono(np.exp)
        return a.phi(e, e, e, lambda J: J.mono(np.exp), lambda J: J.mono(np.exp))
    if name == "log":
        return a.phi(pc.mono(np.log), pc.recip(), -pc.power(2).recip(),
                     lambda J: cst(2.0, J.lo.shape) * J.power(3).recip(), lambda J: J.mono(np.log))
    if name in ("sin", "cos"):
        s, c = (0.0, np.pi / 2) if name == "sin" else (np.pi / 2, np.pi)  # cos' = -sin = sin(x + pi)
        return a.phi(pc.sincos(s), pc.sincos(c), -pc.sincos(s), lambda J: -J.sincos(c), lambda J: J.sincos(s))
    return Quad.of(lin_fn(name, a.first()), a.H.shape[-1])


def _quad_power(a: Quad, k: int) -> Quad:
    shape, pc = a.c.shape, I(a.c, a.c)
    if k == 0:
        return Quad(np.ones(shape), np.zeros_like(a.g), np.zeros_like(a.H), I(np.zeros(shape), np.zeros(shape)))
    if k == 1:
        return a
    if k == 2:
        return a * a
    return a.phi(pc.power(k), cst(k, shape) * pc.power(k - 1), cst(k * (k - 1), shape) * pc.power(k - 2),
                 lambda J: cst(k * (k - 1) * (k - 2), J.lo.shape) * J.power(k - 3), lambda J: J.power(k))


class _QUADS:
    """How `compile_expr` evaluates with own second-order values `Quad` (ctx: (p, m))."""

    what = "second-order"

    @staticmethod
    def const(c):
        def const(env, ctx):
            N, (p, m) = len(next(iter(env.values())).c), ctx
            return Quad(np.full(N, c), np.zeros((N, p)), np.zeros((N, m, m)),
                         I(np.full(N, dn(dn(c) - c)), np.full(N, up(up(c) - c))))
        return const

    power = staticmethod(lambda v, k: _quad_power(v, k))
    recip = staticmethod(lambda v: _quad_power(v, -1))
    fn = staticmethod(lambda name, v: _quad_fn(name, v))


_QUAD_COMPILED: dict = {}


def quad_eval(expr, env, p, m):
    """The own second-order value of a sympy expression (its tree compiled once)."""
    fn = _QUAD_COMPILED.get(expr)
    if fn is None:
        fn = _QUAD_COMPILED[expr] = compile_expr(expr, _QUADS)
    return fn(env, (p, m))


