"""The interval kernel: outward-rounded interval arithmetic over numpy, and the rounding
bounds of float sums and products that every other module of the checker uses.

Every operation rounds outward by at least one ulp (`dn`, `up`), elementary functions by 4
(numpy's are not correctly rounded). `compile_expr` turns a sympy expression into a function
of an environment (symbol -> value) once, in the arithmetic of a `kind` (`INTERVALS` here,
`affine.LINS` and `taylor2.QUADS` in the other modules), a shared sub-expression compiled
once. The engine's twin is `safedoa.enclosures.bounds` (torch, natural extension and CROWN).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

INF = np.inf
FUNCTIONS = ("exp", "log", "tanh", "atan", "tan", "sqrt", "sin", "cos", "Abs")  # sympy names with an extension here
EPS, TINY = 2.0**-52, 5e-324  # |a| 2^-52 >= one ulp of a; the smallest subnormal


def dn(a, k=1):
    """a - k (|a| 2^-52 + 2^-1074): |a| 2^-52 is at least one ulp of a, and the rounding of
    the difference moves it by at most one ulp of a (half the spacing, which at most doubles
    across a power of two), so the result lies below a by more than half an ulp for k = 1
    (covering one correctly rounded operation) and by at least k - 1 ulps. (-inf stays;
    NaN stays NaN, which never proves anything.)"""
    e = np.abs(a) * EPS + TINY
    return a - (e if k == 1 else k * e)


def up(a, k=1):
    """At least k ulps above a (see `dn`)."""
    e = np.abs(a) * EPS + TINY
    return a + (e if k == 1 else k * e)


@dataclass
class I:
    """A batch of intervals [lo, hi] (numpy arrays)."""

    lo: np.ndarray
    hi: np.ndarray

    def __add__(self, o):
        return I(dn(self.lo + o.lo), up(self.hi + o.hi))

    def __neg__(self):
        return I(-self.hi, -self.lo)

    def __sub__(self, o):
        return self + (-o)

    def __mul__(self, o):
        a, b, c, d = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
        if np.isnan(a + b + c + d).any():  # rare: a NaN in, or 0 * inf
            p = np.stack([a, b, c, d])
            p = np.where(np.isnan(p), 0.0, p)  # 0 * inf: the product of 0 and any real is 0
            lo, hi = dn(p.min(0)), up(p.max(0))
            undefined = np.isnan(np.stack([self.lo, self.hi, o.lo, o.hi])).any(0)  # NaN in, NaN out (never proves)
            return I(np.where(undefined, np.nan, lo), np.where(undefined, np.nan, hi))
        return I(dn(np.minimum(np.minimum(a, b), np.minimum(c, d))),
                 up(np.maximum(np.maximum(a, b), np.maximum(c, d))))

    def power(self, k: int):
        if k < 0:
            return self.power(-k).recip()
        if k == 0:
            return I(np.ones_like(self.lo), np.ones_like(self.hi))
        a = self.abs() if k % 2 == 0 else self  # x^k is increasing on a: [lo^k, hi^k]
        lo, hi = a.lo, a.hi
        for _ in range(k - 1):  # k - 1 products, each within 2^-53 of its exact value
            lo, hi = lo * a.lo, hi * a.hi
        out = I(dn(lo, k), up(hi, k))
        return I(np.maximum(out.lo, 0), out.hi) if k % 2 == 0 else out

    def recip(self):
        zero = (self.lo <= 0) & (self.hi >= 0)
        with np.errstate(divide="ignore"):
            lo = np.where(zero, -INF, dn(1 / self.hi))
            hi = np.where(zero, INF, up(1 / self.lo))
        return I(lo, hi)

    def abs(self):
        s = (self.lo < 0) & (self.hi > 0)
        a, b = np.abs(self.lo), np.abs(self.hi)
        return I(np.where(s, 0.0, np.minimum(a, b)), np.maximum(a, b))

    def mono(self, fn):
        with np.errstate(invalid="ignore"):
            return I(dn(fn(self.lo), 5), up(fn(self.hi), 5))  # 4 ulps at least

    def tan(self):
        """tan: increasing between its poles (k + 1/2) pi; an interval that may hold a pole, or
        lies too far out (|x| >= 1e6) to tell its branch in floats, is (-inf, inf)."""
        a, b = self.lo / np.pi + 0.5, self.hi / np.pi + 0.5  # branch k: k <= a <= b < k + 1
        k = np.floor(a)
        with np.errstate(invalid="ignore"):
            one = (np.abs(self.lo) < 1e6) & (np.abs(self.hi) < 1e6) & (a - k > 1e-9) & (k + 1 - b > 1e-9)
        t = self.mono(np.tan)
        return I(np.where(one, t.lo, -INF), np.where(one, t.hi, INF))

    def sincos(self, shift):
        # sin(x + shift); extrema at pi/2 + 2 k pi (max) and -pi/2 + 2 k pi (min)
        lo, hi = self.lo + shift, self.hi + shift
        lo, hi = dn(lo, 2), up(hi, 2)
        a, b = np.sin(lo), np.sin(hi)
        mn, mx = np.minimum(a, b), np.maximum(a, b)
        kmax = np.ceil((lo - np.pi / 2) / (2 * np.pi))
        kmin = np.ceil((lo + np.pi / 2) / (2 * np.pi))
        wide = hi - lo >= 2 * np.pi
        mx = np.where(wide | (np.pi / 2 + 2 * np.pi * kmax <= hi), 1.0, up(mx, 5))
        mn = np.where(wide | (-np.pi / 2 + 2 * np.pi * kmin <= hi), -1.0, dn(mn, 5))
        return I(np.maximum(mn, -1), np.minimum(mx, 1))


_COMPILED: dict = {}  # sympy expression -> its interval function (`compile_expr`), a pure function of it


def evaluate(expr, env, shape):
    """Interval value of a sympy expression (its tree compiled once by `compile_expr`)."""
    fn = _COMPILED.get(expr)
    if fn is None:
        fn = _COMPILED[expr] = compile_expr(expr)
    return fn(env, shape)


def compile_expr(expr, kind=None):
    """The function (env, ctx) -> value of `expr`: the tree walked once into nested functions
    (own walk), with the arithmetic of `kind` (`INTERVALS`, ctx the batch shape, or
    `LINS`, ctx the number of noise symbols); constants rounded outward once."""
    kind = kind or INTERVALS
    if expr.is_Symbol:
        return lambda env, ctx: env[expr]
    if expr.is_Number or expr in (sp.pi, sp.E):
        return kind.const(np.float64(float(expr)))
    if isinstance(expr, sp.Pow):
        base, k = compile_expr(expr.base, kind), expr.exp
        if k.is_Integer:
            k = int(k)
            return lambda env, ctx: kind.power(base(env, ctx), k)
        if k == sp.Rational(1, 2):
            return lambda env, ctx: kind.fn("sqrt", base(env, ctx))
        if k == -sp.Rational(1, 2):
            return lambda env, ctx: kind.recip(kind.fn("sqrt", base(env, ctx)))
        raise ValueError(f"check: no {kind.what} extension for the power {expr}")
    args = [compile_expr(a, kind) for a in expr.args]
    if isinstance(expr, (sp.Add, sp.Mul)):
        add = isinstance(expr, sp.Add)

        def fold(env, ctx):
            out = args[0](env, ctx)
            for a in args[1:]:
                out = out + a(env, ctx) if add else out * a(env, ctx)
            return out
        return fold
    name = expr.func.__name__
    if name not in FUNCTIONS or len(args) != 1:
        raise ValueError(f"check: no {kind.what} extension for {name} in {expr}")
    return lambda env, ctx: kind.fn(name, args[0](env, ctx))


class INTERVALS:
    """How `compile_expr` evaluates with intervals `I`."""

    what = "interval"

    @staticmethod
    def const(c):
        lo, hi = dn(c), up(c)
        return lambda env, shape: I(np.full(shape, lo), np.full(shape, hi))

    @staticmethod
    def power(v, k):
        return v.power(k)

    @staticmethod
    def recip(v):
        return v.recip()

    @staticmethod
    def fn(name, v):
        if name in ("sin", "cos"):
            return v.sincos(0.0 if name == "sin" else np.pi / 2)
        if name == "Abs":
            return v.abs()
        if name == "tan":
            return v.tan()
        return v.mono(getattr(np, {"atan": "arctan"}.get(name, name)))


# ---- grown cells (verified backward reachability) ------------------------------------------

def meet(a: I, b: I) -> I:
    return I(np.maximum(a.lo, b.lo), np.minimum(a.hi, b.hi))


def bounds_of(v: list) -> tuple:
    return np.stack([t.lo for t in v], 1), np.stack([t.hi for t in v], 1)


def ub(x, n):
    """Above a sum of at most 2n + 8 non-negative floats computed in floats."""
    return x * (1 + (2 * n + 8) * EPS) + TINY * (2 * n + 8)


def matmul_err(A, B):
    """fl(A B) and a bound of its error, for stacks of matrices."""
    k = A.shape[-1]
    return A @ B, ub((k + 2) * EPS * (np.abs(A) @ np.abs(B)), k)


def apply_err(A, x):
    y, e = matmul_err(A, x[..., None])
    return y[..., 0], e[..., 0]


def centre_radius(lo, hi, n):
    m = (lo + hi) / 2
    return m, ub(np.maximum(hi - m, m - lo), n)


def chain(terms, upward: bool):
    """A sum rounded after every addition, up (`upward`) or down."""
    acc = terms[0]
    for t in terms[1:]:
        acc = up(acc + t) if upward else dn(acc + t)
    return acc


def cst(v, shape) -> I:
    """The constant v as an interval batch, rounded outward."""
    v = np.float64(v)
    return I(np.full(shape, dn(v)), np.full(shape, up(v)))



def take(v: list, k) -> list:
    """The rows k of each interval batch in v."""
    return [I(t.lo[k], t.hi[k]) for t in v]


def dot(a: list, b: list) -> I:
    out = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        out = out + x * y
    return out


