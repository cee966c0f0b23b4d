"""Rigorous bounds of scalar functions over batches of boxes.

Rounding: +, - and * are rounded outward by one ulp (two for a product with a constant,
whose float differs from the exact constant by half an ulp); powers, constants and the
elementary functions by a relative 1e-15 plus 1e-300.

A *bounded function* is what the verifier needs of every quantity it reasons about
(V_P(x), V_P(f(x)) - V_P(x), g_j(x), f_i(x), ...): three evaluations on a batch.

    fn(x)            values at points, x of shape (batch, n)        -> (batch,)
    fn.bounds(lo,hi) enclosures over boxes [lo, hi] of shape (B, n) -> (L, U), each (B,)
    fn.point(x)      plain float64 value at one point (the re-check of counterexamples)

`SymbolicFunction` implements them for a sympy expression, with interval arithmetic
(`IntervalOps`, rounded outward after every operation) intersected with the mean-value form F(X) in F(c) + sum_i dF/dx_i(X) [x_i - c_i], whose
overestimation shrinks quadratically with the box width.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import sympy as sp
import torch

from ..base.rounding import ulp
from ..problem.symbolic import FLOAT, TORCH, check_supported, evaluate

REL = 1e-15  # outward rounding, relative
ABS = 1e-300  # outward rounding, absolute


def _out(lo, hi, rel=REL):
    """Round an enclosure outward by a relative `rel` (elementary functions, powers)."""
    return lo - (lo.abs() * rel + ABS), hi + (hi.abs() * rel + ABS)


@dataclass(frozen=True)
class Interval:
    """A batch of intervals [lo, hi]; `value` is set for a constant (the float it stands for,
    itself within a relative REL of the exact constant)."""

    lo: torch.Tensor
    hi: torch.Tensor
    value: float | None = None


def point(x) -> Interval:
    """The degenerate intervals [x, x]."""
    return Interval(x, x)


def neg(a: Interval) -> Interval:
    """-a, exactly."""
    return Interval(-a.hi, -a.lo)


def half(a: Interval) -> Interval:
    """a / 2, exactly (a power of two)."""
    return Interval(a.lo / 2, a.hi / 2)


class IntervalOps:
    """Interval arithmetic on batches of intervals (the `ops` of `symbolic.evaluate`)."""

    def const(self, value, like):
        v = torch.full_like(like.lo, value)
        return Interval(*_out(v, v), value=float(value))

    def add(self, a, b):
        return Interval(*ulp(a.lo + b.lo, a.hi + b.hi))

    def mul(self, a, b):
        if b.value is not None:
            a, b = b, a
        if a.value is not None:  # constant times interval: two products, not four
            c = a.value
            if c == 0:
                return a
            lo, hi = (c * b.lo, c * b.hi) if c >= 0 else (c * b.hi, c * b.lo)
            return Interval(*ulp(lo, hi, 2))  # the rounding of c and of the product
        p = torch.stack([a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi])
        p = torch.nan_to_num(p, nan=0.0)  # 0 * inf
        return Interval(*ulp(p.amin(0), p.amax(0)))

    def pow_int(self, a, k):
        if k == 0:
            return self.const(1.0, a)
        if k < 0:
            return self.recip(self.pow_int(a, -k))
        lo, hi = a.lo**k, a.hi**k
        if k % 2 == 1:
            return Interval(*_out(lo, hi))
        straddle = (a.lo < 0) & (a.hi > 0)
        low = torch.where(straddle, torch.zeros_like(lo), torch.minimum(lo, hi))
        return Interval(*_out(low, torch.maximum(lo, hi)))

    def recip(self, a):
        inf = torch.full_like(a.lo, math.inf)
        has_zero = (a.lo <= 0) & (a.hi >= 0)
        lo = torch.where(has_zero, -inf, 1 / a.hi)
        hi = torch.where(has_zero, inf, 1 / a.lo)
        return Interval(*_out(lo, hi))

    def _monotone(self, fn, a):
        return Interval(*_out(fn(a.lo), fn(a.hi)))

    def sqrt(self, a):
        # an interval reaching below 0 gives NaN at its low end, which never certifies
        return self._monotone(torch.sqrt, a)

    def exp(self, a):
        return self._monotone(torch.exp, a)

    def log(self, a):
        return self._monotone(torch.log, a)

    def tanh(self, a):
        return self._monotone(torch.tanh, a)

    def atan(self, a):
        return self._monotone(torch.atan, a)

    def abs(self, a):
        straddle = (a.lo < 0) & (a.hi > 0)
        lo = torch.where(straddle, torch.zeros_like(a.lo), torch.minimum(a.lo.abs(), a.hi.abs()))
        return Interval(lo, torch.maximum(a.lo.abs(), a.hi.abs()))

    def sin(self, a):
        lo, hi = torch.sin(a.lo), torch.sin(a.hi)
        low, high = torch.minimum(lo, hi), torch.maximum(lo, hi)
        two_pi = 2 * math.pi
        # a maximum pi/2 + 2k pi or a minimum -pi/2 + 2k pi inside [a.lo, a.hi]?
        k_max = torch.ceil((a.lo - math.pi / 2) / two_pi)
        has_max = math.pi / 2 + two_pi * k_max <= a.hi
        k_min = torch.ceil((a.lo + math.pi / 2) / two_pi)
        has_min = -math.pi / 2 + two_pi * k_min <= a.hi
        wide = (a.hi - a.lo) >= two_pi
        high = torch.where(has_max | wide, torch.ones_like(high), high)
        low = torch.where(has_min | wide, -torch.ones_like(low), low)
        low, high = _out(low, high)
        return Interval(low.clamp(min=-1), high.clamp(max=1))

    def cos(self, a):
        return self.sin(self.add(a, self.const(math.pi / 2, a)))

    def tan(self, a):
        k = torch.ceil((a.lo - math.pi / 2) / math.pi)
        pole = math.pi / 2 + math.pi * k <= a.hi
        inf = torch.full_like(a.lo, math.inf)
        lo = torch.where(pole, -inf, torch.tan(a.lo))
        hi = torch.where(pole, inf, torch.tan(a.hi))
        return Interval(*_out(lo, hi))


INTERVAL = IntervalOps()


def interval_extension(expr, states, lo: torch.Tensor, hi: torch.Tensor) -> Interval:
    """Natural interval extension of a sympy expression on each of the boxes [lo, hi]."""
    env = {s: Interval(lo[:, i], hi[:, i]) for i, s in enumerate(states)}
    return evaluate(expr, env, INTERVAL, like=Interval(lo[:, 0], hi[:, 0]))


@dataclass(frozen=True, eq=False)
class SymbolicFunction:
    """A scalar sympy expression in `states`, evaluated, bounded and re-checked.

    `bounds` returns the intersection of the natural interval extension and the mean-value
    form (gradients taken symbolically once, at construction; natural extension alone when
    the gradient uses an operation without an interval extension, such as sign).
    """

    expr: sp.Expr
    states: tuple
    name: str = ""
    grad: tuple = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "expr", sp.sympify(self.expr))
        object.__setattr__(self, "states", tuple(self.states))
        check_supported(self.expr, self.name or str(self.expr))
        grad = tuple(sp.diff(self.expr, s) for s in self.states)
        try:  # |x| differentiates to sign(x), which has no interval extension here
            for g in grad:
                check_supported(g, "gradient")
        except ValueError:
            grad = ()  # natural interval extension only
        object.__setattr__(self, "grad", grad)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        env = {s: x[:, i] for i, s in enumerate(self.states)}
        return evaluate(self.expr, env, TORCH, like=x[:, 0])

    def point(self, x) -> float:
        env = dict(zip(self.states, map(float, x)))
        return float(evaluate(self.expr, env, FLOAT))

    def natural(self, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        iv = interval_extension(self.expr, self.states, lo, hi)
        return iv.lo, iv.hi

    def bounds(self, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        L, U, _ = self.bounds_and_widths(lo, hi)
        return L, U

    def bounds_and_widths(self, lo, hi):
        """(L, U, widths): the enclosure and, per coordinate, the width that coordinate adds
        to the mean-value form (batch, n), which tells the verifier where to split."""
        widths = torch.zeros_like(lo)
        if not self.grad:
            return *self.natural(lo, hi), widths
        F, *G = interval_extension([self.expr, *self.grad], self.states, lo, hi)  # one shared walk
        c = (lo + hi) / 2
        mL, mU = self.natural(c, c)
        for i, d in enumerate(G):
            if self.grad[i] == 0:
                continue
            term = INTERVAL.mul(d, Interval(lo[:, i] - c[:, i], hi[:, i] - c[:, i]))
            mL, mU = _out(mL + term.lo, mU + term.hi)
            widths[:, i] = term.hi - term.lo
        return torch.maximum(F.lo, mL), torch.minimum(F.hi, mU), widths
