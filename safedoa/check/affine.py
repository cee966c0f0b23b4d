"""The checker's own affine arithmetic: values c + g . w + r (|w_k| <= 1, r an interval), a
first-order Taylor model with an interval remainder, every float error bounded into r. The
engine's twin is `safedoa.enclosures.affine` (torch); this is the same mathematics written again over
`intervals.I` and numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .intervals import EPS, INF, I, centre_radius, compile_expr, cst, dn, ub, up


@dataclass
class Lin:
    """An own affine-arithmetic value {c + g . w + r : |w_k| <= 1, r in [r.lo, r.hi]}, a batch
    (the mathematics of `safedoa.enclosures.affine`, written again over `I` and numpy)."""

    c: np.ndarray
    g: np.ndarray
    r: I

    def rad(self):
        return ub(np.abs(self.g).sum(-1), self.g.shape[-1])

    def lin(self) -> I:
        R = self.rad()
        return I(dn(self.c - R, 2), up(self.c + R, 2))

    def range(self) -> I:
        return self.lin() + self.r

    def __add__(self, o):
        c, g = self.c + o.c, self.g + o.g
        e = ub(EPS * (np.abs(c) + np.abs(g).sum(-1)), g.shape[-1])
        return Lin(c, g, self.r + o.r + I(-e, e))

    def __mul__(self, o):
        p = self.g.shape[-1]
        c = self.c * o.c
        g = self.c[:, None] * o.g + o.c[:, None] * self.g
        e = ub(EPS * np.abs(c) + 4 * EPS * (np.abs(self.c)[:, None] * np.abs(o.g)
                                               + np.abs(o.c)[:, None] * np.abs(self.g)).sum(-1), p)
        RR = ub(self.rad() * o.rad(), p)
        slack = ub((2 * p + 8) * EPS * RR, p)
        if o is self:  # (g . w)^2 in [0, R^2]
            quad = I(np.zeros_like(c), RR)
        else:
            pr = self.g * o.g
            off = RR - np.abs(pr).sum(-1)
            quad = I(np.minimum(pr, 0).sum(-1) - off - slack, np.maximum(pr, 0).sum(-1) + off + slack)
        return Lin(c, g, quad + self.lin() * o.r + o.range() * self.r + I(-e, e))

    def where(self, mask, o):
        return Lin(np.where(mask, self.c, o.c), np.where(mask[:, None], self.g, o.g),
                    I(np.where(mask, self.r.lo, o.r.lo), np.where(mask, self.r.hi, o.r.hi)))

    @staticmethod
    def of(iv: I, p):
        """An interval as a value with no linear part."""
        z = np.zeros_like(iv.lo)
        return Lin(z, np.zeros(z.shape + (p,)), I(np.nan_to_num(iv.lo, nan=-INF), np.nan_to_num(iv.hi, nan=INF)))

    def phi(self, f0: I, f1: I, f2, fn):
        """fn(self) by Taylor about c with the Lagrange remainder: f0, f1 enclose fn(c) and
        fn'(c), f2(J) encloses fn'' on the interval J, fn(J) is the fallback."""
        p, rng = self.g.shape[-1], self.range()
        c0, e0 = centre_radius(f0.lo, f0.hi, 1)
        m1, r1 = centre_radius(f1.lo, f1.hi, 1)
        g = m1[:, None] * self.g
        R = self.rad()
        e = ub(e0 + r1 * R + EPS * np.abs(g).sum(-1), p)
        D = ub(R + np.maximum(np.abs(self.r.lo), np.abs(self.r.hi)), 1)
        with np.errstate(invalid="ignore", over="ignore"):
            hull = I(np.minimum(rng.lo, self.c), np.maximum(rng.hi, self.c))  # xi between c and x
            t = f2(hull) * I(np.zeros_like(D), ub(D * D, 1))
            out = Lin(c0, g, f1 * self.r + I(t.lo / 2, t.hi / 2) + I(-e, e))
        ok = np.isfinite(out.r.lo) & np.isfinite(out.r.hi) & np.isfinite(c0) & np.isfinite(g).all(-1)
        return out if ok.all() else out.where(ok, Lin.of(fn(rng), p))


def lin_power(a: Lin, k: int) -> Lin:
    shape = a.c.shape
    if k == 0:
        return Lin(np.ones(shape), np.zeros_like(a.g), I(np.zeros(shape), np.zeros(shape)))
    if k == 1:
        return a
    if k == 2:
        return a * a
    pc = I(a.c, a.c)
    return a.phi(pc.power(k), cst(k, shape) * pc.power(k - 1), lambda J: cst(k * (k - 1), shape) * J.power(k - 2),
                 lambda J: J.power(k))


def _lin_sqrt(a: Lin) -> Lin:
    shape, pc = a.c.shape, I(a.c, a.c)
    s = pc.mono(np.sqrt)
    return a.phi(s, cst(0.5, shape) * s.recip(), lambda J: cst(-0.25, shape) * J.mono(np.sqrt).power(3).recip(),
                 lambda J: J.mono(np.sqrt))


def lin_fn(name: str, a: Lin) -> Lin:
    """exp, log, tanh, atan, tan, sin, cos and Abs of an own affine value."""
    shape, pc, one = a.c.shape, I(a.c, a.c), cst(1.0, a.c.shape)
    if name == "sqrt":
        return _lin_sqrt(a)
    if name == "exp":
        e = pc.mono(np.exp)
        return a.phi(e, e, lambda J: J.mono(np.exp), lambda J: J.mono(np.exp))
    if name == "log":
        return a.phi(pc.mono(np.log), pc.recip(), lambda J: -J.power(2).recip(), lambda J: J.mono(np.log))
    if name == "tanh":
        t = pc.mono(np.tanh)
        return a.phi(t, one - t.power(2), lambda J: cst(-2.0, shape) * J.mono(np.tanh) * (one - J.mono(np.tanh).power(2)),
                     lambda J: J.mono(np.tanh))
    if name == "atan":
        return a.phi(pc.mono(np.arctan), (one + pc.power(2)).recip(),
                     lambda J: cst(-2.0, shape) * J * (one + J.power(2)).power(2).recip(), lambda J: J.mono(np.arctan))
    if name == "tan":  # tan' = 1 + tan^2, tan'' = 2 tan (1 + tan^2); across a pole the fallback is (-inf, inf)
        t = pc.tan()
        return a.phi(t, one + t.power(2), lambda J: cst(2.0, shape) * J.tan() * (one + J.tan().power(2)),
                     lambda J: J.tan())
    if name in ("sin", "cos"):
        s, c = (0.0, np.pi / 2) if name == "sin" else (np.pi / 2, np.pi)  # cos' = -sin = sin(x + pi)
        return a.phi(pc.sincos(s), pc.sincos(c), lambda J: -J.sincos(s), lambda J: J.sincos(s))
    rng = a.range()  # Abs
    neg = Lin(-a.c, -a.g, -a.r)
    out = a.where(rng.lo >= 0, neg)
    across = ~((rng.lo >= 0) | (rng.hi <= 0))
    return out.where(~across, Lin.of(rng.abs(), a.g.shape[-1]))


class LINS:
    """How `compile_expr` evaluates with own affine values `Lin`."""

    what = "affine"

    @staticmethod
    def const(c):  # the exact number lies in [dn(c), up(c)], as for intervals
        def const(env, p):
            N = len(next(iter(env.values())).c)
            return Lin(np.full(N, c), np.zeros((N, p)), I(np.full(N, dn(dn(c) - c)), np.full(N, up(up(c) - c))))
        return const

    power = staticmethod(lambda v, k: lin_power(v, k))
    recip = staticmethod(lambda v: lin_power(v, -1))
    fn = staticmethod(lambda name, v: lin_fn(name, v))


_LIN_COMPILED: dict = {}


def lin_eval(expr, env, p):
    """The own affine-arithmetic value of a sympy expression (its tree compiled once)."""
    fn = _LIN_COMPILED.get(expr)
    if fn is None:
        fn = _LIN_COMPILED[expr] = compile_expr(expr, LINS)
    return fn(env, p)


