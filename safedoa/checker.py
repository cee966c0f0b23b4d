"""An independent re-validation of a certificate (`safedoa check CERT.json`).

The system is the certificate's statement, rebuilt from its data (`safedoa.certfile`,
`safedoa.statement`): no file the certificate names is imported, and the statement proved is
printed with its digest. Nothing here evaluates with `safedoa.bounds`, `safedoa.netbounds`,
`safedoa.symbolic`, `safedoa.verify` or `safedoa.grow`: the conditions ((a), (b), (c) of Section IX-B, or (s) of the shell form)
are rebuilt from the recorded levels, and every leaf box recorded by the branch and bound is
re-proved with a separately written numpy interval arithmetic (lower/upper arrays, every
operation rounded outward by at least one ulp (`_dn`, `_up`), elementary functions by 4), by the natural
extension intersected with a mean-value form (interval gradients by the chain rule). A leaf
the bounds cannot decide is bisected along one coordinate at a time (its widest side), up to
`depth` times and `budget` sub-boxes per leaf (`prove`), so that memory and time stay bounded
in any dimension. Before that, the leaves are checked to partition X exactly: descending from
X, every node is either a recorded leaf or is split in two along a coordinate that separates
all the leaves inside it. Grown cells are re-validated round by round with own enclosures of
f^j (`Reach`, `check_cells`), affine ones included (`Taylor`: the same mathematics as
`safedoa.reach`, written again).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import cached_property
from fractions import Fraction
from pathlib import Path

import numpy as np
import sympy as sp

from .certfile import CertificateError, NotACertificate, read_certificate, sha256

_INF = np.inf


_EPS, _TINY = 2.0**-52, 5e-324  # |a| 2^-52 >= one ulp of a; the smallest subnormal


def _dn(a, k=1):
    """a - k (|a| 2^-52 + 2^-1074): |a| 2^-52 is at least one ulp of a, and the rounding of
    the difference moves it by at most one ulp of a (half the spacing, which at most doubles
    across a power of two), so the result lies below a by more than half an ulp for k = 1
    (covering one correctly rounded operation) and by at least k - 1 ulps. (-inf stays;
    NaN stays NaN, which never proves anything.)"""
    e = np.abs(a) * _EPS + _TINY
    return a - (e if k == 1 else k * e)


def _up(a, k=1):
    """At least k ulps above a (see `_dn`)."""
    e = np.abs(a) * _EPS + _TINY
    return a + (e if k == 1 else k * e)


@dataclass
class I:
    """A batch of intervals [lo, hi] (numpy arrays)."""

    lo: np.ndarray
    hi: np.ndarray

    def __add__(self, o):
        return I(_dn(self.lo + o.lo), _up(self.hi + o.hi))

    def __neg__(self):
        return I(-self.hi, -self.lo)

    def __sub__(self, o):
        return self + (-o)

    def __mul__(self, o):
        a, b, c, d = self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi
        if np.isnan(a + b + c + d).any():  # rare: a NaN in, or 0 * inf
            p = np.stack([a, b, c, d])
            p = np.where(np.isnan(p), 0.0, p)  # 0 * inf: the product of 0 and any real is 0
            lo, hi = _dn(p.min(0)), _up(p.max(0))
            undefined = np.isnan(np.stack([self.lo, self.hi, o.lo, o.hi])).any(0)  # NaN in, NaN out (never proves)
            return I(np.where(undefined, np.nan, lo), np.where(undefined, np.nan, hi))
        return I(_dn(np.minimum(np.minimum(a, b), np.minimum(c, d))),
                 _up(np.maximum(np.maximum(a, b), np.maximum(c, d))))

    def power(self, k: int):
        if k < 0:
            return self.power(-k).recip()
        if k == 0:
            return I(np.ones_like(self.lo), np.ones_like(self.hi))
        a = self.abs() if k % 2 == 0 else self  # x^k is increasing on a: [lo^k, hi^k]
        lo, hi = a.lo, a.hi
        for _ in range(k - 1):  # k - 1 products, each within 2^-53 of its exact value
            lo, hi = lo * a.lo, hi * a.hi
        out = I(_dn(lo, k), _up(hi, k))
        return I(np.maximum(out.lo, 0), out.hi) if k % 2 == 0 else out

    def recip(self):
        zero = (self.lo <= 0) & (self.hi >= 0)
        with np.errstate(divide="ignore"):
            lo = np.where(zero, -_INF, _dn(1 / self.hi))
            hi = np.where(zero, _INF, _up(1 / self.lo))
        return I(lo, hi)

    def abs(self):
        s = (self.lo < 0) & (self.hi > 0)
        a, b = np.abs(self.lo), np.abs(self.hi)
        return I(np.where(s, 0.0, np.minimum(a, b)), np.maximum(a, b))

    def mono(self, fn):
        with np.errstate(invalid="ignore"):
            return I(_dn(fn(self.lo), 5), _up(fn(self.hi), 5))  # 4 ulps at least

    def sincos(self, shift):
        # sin(x + shift); extrema at pi/2 + 2 k pi (max) and -pi/2 + 2 k pi (min)
        lo, hi = self.lo + shift, self.hi + shift
        lo, hi = _dn(lo, 2), _up(hi, 2)
        a, b = np.sin(lo), np.sin(hi)
        mn, mx = np.minimum(a, b), np.maximum(a, b)
        kmax = np.ceil((lo - np.pi / 2) / (2 * np.pi))
        kmin = np.ceil((lo + np.pi / 2) / (2 * np.pi))
        wide = hi - lo >= 2 * np.pi
        mx = np.where(wide | (np.pi / 2 + 2 * np.pi * kmax <= hi), 1.0, _up(mx, 5))
        mn = np.where(wide | (-np.pi / 2 + 2 * np.pi * kmin <= hi), -1.0, _dn(mn, 5))
        return I(np.maximum(mn, -1), np.minimum(mx, 1))


_COMPILED: dict = {}  # sympy expression -> its interval function (`_compile`), a pure function of it


def _eval(expr, env, shape):
    """Interval value of a sympy expression (its tree compiled once by `_compile`)."""
    fn = _COMPILED.get(expr)
    if fn is None:
        fn = _COMPILED[expr] = _compile(expr)
    return fn(env, shape)


def _compile(expr, kind=None):
    """The function (env, ctx) -> value of `expr`: the tree walked once into nested functions
    (own walk), with the arithmetic of `kind` (`_INTERVALS`, ctx the batch shape, or
    `_LINS`, ctx the number of noise symbols); constants rounded outward once."""
    kind = kind or _INTERVALS
    if expr.is_Symbol:
        return lambda env, ctx: env[expr]
    if expr.is_Number or expr in (sp.pi, sp.E):
        return kind.const(np.float64(float(expr)))
    if isinstance(expr, sp.Pow):
        base, k = _compile(expr.base, kind), expr.exp
        if k.is_Integer:
            k = int(k)
            return lambda env, ctx: kind.power(base(env, ctx), k)
        if k == sp.Rational(1, 2):
            return lambda env, ctx: kind.fn("sqrt", base(env, ctx))
        if k == -sp.Rational(1, 2):
            return lambda env, ctx: kind.recip(kind.fn("sqrt", base(env, ctx)))
        raise ValueError(f"check: no {kind.what} extension for the power {expr}")
    args = [_compile(a, kind) for a in expr.args]
    if isinstance(expr, (sp.Add, sp.Mul)):
        add = isinstance(expr, sp.Add)

        def fold(env, ctx):
            out = args[0](env, ctx)
            for a in args[1:]:
                out = out + a(env, ctx) if add else out * a(env, ctx)
            return out
        return fold
    name = expr.func.__name__
    if name not in ("exp", "log", "tanh", "atan", "sqrt", "sin", "cos", "Abs") or len(args) != 1:
        raise ValueError(f"check: no {kind.what} extension for {name} in {expr}")
    return lambda env, ctx: kind.fn(name, args[0](env, ctx))


class _INTERVALS:
    """How `_compile` evaluates with intervals `I`."""

    what = "interval"

    @staticmethod
    def const(c):
        lo, hi = _dn(c), _up(c)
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
        return v.mono(getattr(np, {"atan": "arctan"}.get(name, name)))


def _affine(x: I, W, b=None):
    """W x + b for intervals x (batch, k): centre-radius with an explicit rounding bound."""
    c, r = (x.lo + x.hi) / 2, _up(np.maximum(x.hi - (x.lo + x.hi) / 2, (x.lo + x.hi) / 2 - x.lo))
    Wa = np.abs(W)
    yc, yr = c @ W.T, r @ Wa.T
    mag = np.abs(c) @ Wa.T + yr
    if b is not None:
        yc, mag = yc + b, mag + np.abs(b)
    err = _up(yr + (W.shape[1] + 4) * 2.0**-52 * mag)
    return I(_dn(yc - err), _up(yc + err))


def net_bounds(weights, biases, x: I):
    """(value interval (batch,), gradient interval (batch, n)) of the tanh network on boxes."""
    h, slopes = x, []
    for l, (W, b) in enumerate(zip(weights, biases)):
        z = _affine(h, W, b)
        if l == len(weights) - 1:
            break
        t = z.mono(np.tanh)
        far = np.maximum(np.abs(z.lo), np.abs(z.hi))
        near = np.where((z.lo < 0) & (z.hi > 0), 0.0, np.minimum(np.abs(z.lo), np.abs(z.hi)))
        slopes.append(I(np.maximum(_dn(1 - _up(np.tanh(far), 5) ** 2, 5), 0), np.minimum(_up(1 - _dn(np.tanh(near), 5) ** 2, 5), 1)))
        h = t
    value = I(z.lo[:, 0], z.hi[:, 0])
    g = I(np.broadcast_to(weights[-1][0], slopes[-1].lo.shape).copy(), np.broadcast_to(weights[-1][0], slopes[-1].lo.shape).copy())
    for l in range(len(weights) - 2, -1, -1):
        g = _affine(g * slopes[l], weights[l].T)
    return value, g


class Checker:
    """The scalar functions of the conditions, with natural + mean-value interval bounds."""

    def __init__(self, states, f, g, P, weights, biases, lyapunov=None, h=None, theta=()):
        self.states, self.f, self.g = states, list(f), list(g)
        self.theta = tuple(theta)  # disturbances (symbol, lo, hi): f's other symbols, free at every step
        self.axes = (*states, *(t for t, _, _ in self.theta))  # a box's columns: x, then theta (X x Theta)
        self.Theta = tuple(np.array([b[k] for b in self.theta], float) for k in (1, 2))  # (lo, hi), empty without
        self.W, self.b = weights, biases
        V = sp.expand((sp.Matrix(states).T * sp.Matrix(P.tolist()) * sp.Matrix(states))[0])
        self.sym = {"V": V, **{f"g{j}": gj for j, gj in enumerate(g)}, **{f"f{i}": fi for i, fi in enumerate(f)}}
        self.sym["dV"] = V.xreplace(dict(zip(states, f))) - V  # V_P(f(x)) - V_P(x), unexpanded
        if lyapunov is not None:
            self.sym["L"] = lyapunov
            self._step_difference(lyapunov, h)
        self.grad = {}  # name -> its gradient, derived where a bound first needs it
        self.Df = [[sp.diff(fi, s) for s in states] for fi in f]
        self.Df_axes = [[sp.diff(fi, s) for s in self.axes] for fi in f]  # in x and theta

    def hessians(self) -> list:
        """The second derivatives of f that are not 0: (i, k, l, d^2 f_i / dx_k dx_l), k <= l."""
        st = self.states
        terms = [(i, k, l, sp.diff(fi, st[k], st[l])) for i, fi in enumerate(self.f)
                 for k in range(len(st)) for l in range(k, len(st))]
        return [t for t in terms if t[3] != 0]

    def _step_difference(self, L, h):
        """L(f(x)) - L(x) = h G(x) + h^2 int_0^1 (1 - t) F^T D^2 L(x + t h F) F dt with
        F = (f(x) - x) / h and G = grad L . F, in exact rationals (own derivation)."""
        st = self.states
        rational = lambda e: e.replace(lambda a: a.is_Float, lambda a: sp.Rational(a))  # noqa: E731
        h = sp.Rational(h) if h else sp.Integer(1)
        F = [sp.expand((rational(fi) - x) / h) for fi, x in zip(self.f, st)]
        self.sym["G"] = sp.expand(sum(sp.diff(L, x) * Fi for x, Fi in zip(st, F)))
        self.sym["Ldiff"] = L.subs(dict(zip(st, self.f)), simultaneous=True) - L
        H = [(k, l, sp.diff(L, st[k], st[l])) for k in range(len(st)) for l in range(k, len(st))]
        self.step = {"h": float(h), "F": F, "H": [t for t in H if t[2] != 0]}

    def _env(self, lo, hi):
        return {s: I(lo[:, i], hi[:, i]) for i, s in enumerate(self.axes[:lo.shape[1]])}

    def _mv(self, nat: I, centre: I, grad: list, lo, hi):
        c = (lo + hi) / 2
        r = _up(np.maximum(hi - c, c - lo))
        spread = np.zeros(lo.shape[0])
        for i, gi in enumerate(grad):
            spread = _up(spread + _up(np.maximum(np.abs(gi.lo), np.abs(gi.hi)) * r[:, i]))
        return I(np.maximum(nat.lo, _dn(centre.lo - spread)), np.minimum(nat.hi, _up(centre.hi + spread)))

    def bounds(self, name, lo, hi) -> I:
        shape = (lo.shape[0],)
        c = (lo + hi) / 2
        env, cenv = self._env(lo, hi), self._env(c, c)
        if name == "dL":
            h = I(np.full(shape, _dn(self.step["h"])), np.full(shape, _up(self.step["h"])))
            out = h * self.bounds("G", lo, hi)
            if self.step["H"]:  # Y: the hull of the x part of the box and [f] (over Theta too)
                n = len(self.states)
                fx = [_eval(fi, env, shape) for fi in self.f]
                ylo = np.minimum(lo[:, :n], np.stack([v.lo for v in fx], 1))
                yhi = np.maximum(hi[:, :n], np.stack([v.hi for v in fx], 1))
                Fv = [_eval(e, env, shape) for e in self.step["F"]]
                yenv = self._env(ylo, yhi)
                q = I(np.zeros(shape), np.zeros(shape))
                for k, l, e in self.step["H"]:
                    t = _eval(e, yenv, shape) * (Fv[k].power(2) if k == l else Fv[k] * Fv[l])
                    q = q + (I(t.lo / 2, t.hi / 2) if k == l else t)
                out = out + h * h * q
            return _meet(out, _eval(self.sym["Ldiff"], env, shape))
        if name in self.sym:
            nat = _eval(self.sym[name], env, shape)
            key = (name, lo.shape[1])  # on boxes of X, or of X x Theta
            if key not in self.grad:
                self.grad[key] = [sp.diff(self.sym[name], s) for s in self.axes[:lo.shape[1]]]
            grad = [_eval(d, env, shape) for d in self.grad[key]]
            return self._mv(nat, _eval(self.sym[name], cenv, shape), grad, lo, hi)
        n, m = len(self.states), lo.shape[1]  # W_N reads the x columns of a box of X (x Theta)
        Wx, gx = net_bounds(self.W, self.b, I(lo[:, :n], hi[:, :n]))
        Wc, _ = net_bounds(self.W, self.b, I(c[:, :n], c[:, :n]))
        zero = I(np.zeros(shape), np.zeros(shape))
        gW = [I(gx.lo[:, i], gx.hi[:, i]) for i in range(n)] + [zero] * (m - n)  # W_N(x) is free of theta
        if name == "W":
            return self._mv(Wx, Wc, gW, lo, hi)
        # dW = W(f(x)) - W(x): gradient (grad W)(f(x)) Df(x) - (grad W)(x), over x and theta
        fx = [_eval(fi, env, shape) for fi in self.f]
        fc = [_eval(fi, cenv, shape) for fi in self.f]
        Wf, gf = net_bounds(self.W, self.b, I(np.stack([v.lo for v in fx], 1), np.stack([v.hi for v in fx], 1)))
        Wfc, _ = net_bounds(self.W, self.b, I(np.stack([v.lo for v in fc], 1), np.stack([v.hi for v in fc], 1)))
        grad = []
        for i in range(m):
            gi = -gW[i]
            for j in range(len(self.f)):
                gi = gi + I(gf.lo[:, j], gf.hi[:, j]) * _eval(self.Df_axes[j][i], env, shape)
            grad.append(gi)
        return self._mv(Wf - Wx, Wfc - Wc, grad, lo, hi)


def conditions(cert: dict, n_g: int, box) -> dict:
    """(premise, conclusion) per condition: lists of (name, lo, hi, strict), from the
    recorded levels and the statement's box X alone: (q) of the quadratic core (Section
    IX-A), (a), (b), (c) of Section IX-B, or (s) of the shell form, (L) of a Lyapunov core."""
    c2, w1, w2, eps = cert["c2"], cert["w1"], cert["w2"], cert["eps"]
    n = len(box)
    safe = [(f"g{j}", -_INF, 1.0, True) for j in range(n_g)]
    c = [("dW", -_INF, -eps, eps == 0)] + safe + [(f"f{i}", box[i][0], box[i][1], False) for i in range(n)]
    c1, cq = cert["c1"], cert["c2_quadratic"]  # (q): c1 <= V_P <= c2 => V_P(f) - V_P <= -eps, g < 1
    out = {"q": ([("V", c1, cq, False)], [("dV", -_INF, -cert["quadratic"]["eps"], False)] + safe)}
    ly = cert.get("lyapunov")
    if ly and math.isfinite(ly["level"]):  # (L): a Lyapunov candidate's level, ours
        cL = [("dL", -_INF, -ly["eps"], ly["eps"] == 0)] + c[1:]
        out["L"] = ([("V", cert["c2_quadratic"], _INF, False), ("L", -_INF, ly["level"], False)], cL)
    if not cert.get("verified"):
        return out
    if cert.get("form", "paper") == "shell":  # (s): the shell form, ours
        return out | {"s": ([("V", c2, _INF, False), ("W", -_INF, w2, False)], c)}
    return out | {"a": ([("W", -_INF, w1, False)], [("V", -_INF, c2, False)]),
                  "b": ([("V", -_INF, c2, False)], [("W", -_INF, w2, False)]),
                  "c": ([("W", w1, w2, False)], c)}


def _holds(iv, lo, hi, strict):
    return ((iv.lo > lo) & (iv.hi < hi)) if strict else ((iv.lo >= lo) & (iv.hi <= hi))


def _impossible(iv, lo, hi, strict):
    return ((iv.hi <= lo) | (iv.lo >= hi)) if strict else ((iv.hi < lo) | (iv.lo > hi))


def partition_error(lo, hi, root_lo, root_hi, max_depth: int = 200) -> str | None:
    """None if the boxes (lo, hi) partition [root_lo, root_hi] exactly, else what is wrong.
    Descends from X one level at a time, all nodes of a level at once: a node is a leaf
    exactly (and then holds no other leaf), or is halved along its first coordinate whose
    midpoint separates all the leaves inside it, and each half holds a leaf."""
    if np.any(lo < root_lo) or np.any(hi > root_hi) or np.any(lo >= hi):
        return "a leaf box lies outside X or is empty"
    box = lambda k: f"{nlo[k].tolist()} .. {nhi[k].tolist()}"  # noqa: E731
    nlo, nhi = root_lo[None].astype(float), root_hi[None].astype(float)
    leaf, node = np.arange(len(lo)), np.zeros(len(lo), np.int64)  # leaves still open, their node
    for _ in range(max_depth * len(root_lo)):
        if len(nlo) == 0:
            return None
        count = np.bincount(node, minlength=len(nlo))
        if np.any(count == 0):
            return f"no leaf covers the box {box(int(np.argmin(count)))}"
        exact = np.all(lo[leaf] == nlo[node], 1) & np.all(hi[leaf] == nhi[node], 1)
        done = np.zeros(len(nlo), bool)
        done[node[exact]] = True
        if np.any(done & (count > 1)):
            return f"leaves overlap in the box {box(int(np.argmax(done & (count > 1))))}"
        open_ = ~done[node]
        leaf, node = leaf[open_], node[open_]
        mid = (nlo + nhi) / 2
        apart = (hi[leaf] <= mid[node]) | (lo[leaf] >= mid[node])  # (leaves, n)
        mixed = np.stack([np.bincount(node, ~apart[:, d], len(nlo)) for d in range(len(root_lo))], 1) > 0
        stuck = ~done & mixed.all(1)  # no coordinate separates the node's leaves
        if np.any(stuck):
            return f"leaves inside {box(int(np.argmax(stuck)))} are not a bisection of it"
        split = ~done
        d = np.argmin(mixed, 1)  # the first coordinate that separates a node's leaves
        parents = np.nonzero(split)[0]
        h1, l2 = nhi[parents].copy(), nlo[parents].copy()
        rows = np.arange(len(parents))
        h1[rows, d[parents]] = l2[rows, d[parents]] = mid[parents, d[parents]]
        nlo = np.stack([nlo[parents], l2], 1).reshape(-1, len(root_lo))  # children 2i, 2i + 1
        nhi = np.stack([h1, nhi[parents]], 1).reshape(-1, len(root_lo))
        rank = np.cumsum(split) - 1
        right = lo[leaf, d[node]] >= mid[node, d[node]]
        node = 2 * rank[node] + right
    return "partition deeper than the check allows"


CHUNK = 4096  # boxes `prove` bounds at a time


def prove(test, lo, hi, depth: int = 16, budget: int = 2048, chunk: int = CHUNK, tick=None):
    """Prove `test(lo, hi, own)` (a boolean per box; `own`: the index of the box each one
    was bisected from) on every box, bisecting a box it cannot decide along its widest side
    relative to its leaf, one coordinate at a time, up to `depth` times and `budget`
    sub-boxes per leaf. Memory stays bounded (depth first, at
    most `chunk` boxes bounded at a time). Returns the index of the first box not proved,
    or None. `tick(k)`, if given, is told each time k more boxes are proved (a progress bar)."""
    spent = np.zeros(len(lo), np.int64)
    for s in range(0, len(lo), chunk):
        stop = min(s + chunk, len(lo))
        stack = [(lo[s:stop], hi[s:stop], np.arange(s, stop), np.zeros(stop - s, int))]
        while stack:
            blo, bhi, own, dep = stack.pop()
            if len(blo) > chunk:
                stack.append((blo[chunk:], bhi[chunk:], own[chunk:], dep[chunk:]))
                blo, bhi, own, dep = blo[:chunk], bhi[:chunk], own[:chunk], dep[:chunk]
            bad = ~test(blo, bhi, own)
            if not bad.any():
                continue
            blo, bhi, own, dep = blo[bad], bhi[bad], own[bad], dep[bad]
            np.add.at(spent, own, 2)
            over = (dep >= depth) | (spent[own] > budget)
            if over.any():
                return int(own[over][0])
            d = np.argmax((bhi - blo) / (hi[own] - lo[own]), 1)
            rows = np.arange(len(blo))
            mid = (blo[rows, d] + bhi[rows, d]) / 2
            h1, l2 = bhi.copy(), blo.copy()
            h1[rows, d], l2[rows, d] = mid, mid
            stack.append((np.concatenate([blo, l2]), np.concatenate([h1, bhi]),
                          np.concatenate([own, own]), np.concatenate([dep, dep]) + 1))
        if tick:
            tick(stop - s)
    return None


def check_condition(checker: Checker, premise, conclusion, lo, hi, depth: int = 16, budget: int = 2048, tick=None):
    """Re-prove "premise impossible or conclusion holds" on every box; returns the index
    of the first leaf that could not be re-proved, or None."""
    cost = lambda lim: {"W": 1, "dW": 2}.get(lim[0], 0)  # noqa: E731  symbolic functions first
    premise, conclusion = sorted(premise, key=cost), sorted(conclusion, key=cost)

    def test(blo, bhi, own):
        """Each function is bounded only on the boxes still undecided when its turn comes."""
        ok = np.zeros(len(blo), bool)
        for name, a, b, strict in premise:
            idx = np.nonzero(~ok)[0]
            if len(idx):
                ok[idx] = _impossible(checker.bounds(name, blo[idx], bhi[idx]), a, b, strict)
        idx = np.nonzero(~ok)[0]
        for name, a, b, strict in conclusion:
            if len(idx):
                idx = idx[_holds(checker.bounds(name, blo[idx], bhi[idx]), a, b, strict)]
        ok[idx] = True
        return ok

    return prove(test, lo, hi, depth, budget, tick=tick)


# Leaves of a condition re-proved by one task on a cluster, a whole number of `prove`'s chunks:
# the parts then meet the same chunks in the same order as one process, and a refusal names
# the same first leaf.
LEAVES_PER_TASK = 24 * CHUNK


def check_leaves(checker: Checker, premise, conclusion, lo, hi, depth: int = 16, budget: int = 2048, tick=None,
                 cluster=None):
    """`check_condition` on the leaves [lo, hi], here or, with a `cluster`, in parts of at
    most `LEAVES_PER_TASK` leaves on its workers (the same proofs: each leaf is re-proved on
    its own, and the same verdict). Returns the index of the first leaf not re-proved, or None."""
    if cluster is None or len(lo) <= LEAVES_PER_TASK:
        return check_condition(checker, premise, conclusion, lo, hi, depth, budget, tick)
    on = cluster.scatter(checker)
    starts = range(0, len(lo), LEAVES_PER_TASK)
    items = [(on, premise, conclusion, lo[a:a + LEAVES_PER_TASK], hi[a:a + LEAVES_PER_TASK], depth, budget)
             for a in starts]
    bad = cluster.map(_leaves_part, items, sizes=[len(it[3]) for it in items], tick=tick, window=2 * cluster.workers)
    return next((a + k for a, k in zip(starts, bad) if k is not None), None)


def _leaves_part(checker, *args):
    with np.errstate(over="ignore", invalid="ignore"):  # as `check_certificate`, on a worker
        return check_condition(checker, *args)


# ---- grown cells (verified backward reachability) ------------------------------------------

def _meet(a: I, b: I) -> I:
    return I(np.maximum(a.lo, b.lo), np.minimum(a.hi, b.hi))


def _stack(v: list) -> tuple:
    return np.stack([t.lo for t in v], 1), np.stack([t.hi for t in v], 1)


def _ub(x, n):
    """Above a sum of at most 2n + 8 non-negative floats computed in floats."""
    return x * (1 + (2 * n + 8) * _EPS) + _TINY * (2 * n + 8)


def _prod(A, B):
    """fl(A B) and a bound of its error, for stacks of matrices."""
    k = A.shape[-1]
    return A @ B, _ub((k + 2) * _EPS * (np.abs(A) @ np.abs(B)), k)


def _apply(A, x):
    y, e = _prod(A, x[..., None])
    return y[..., 0], e[..., 0]


def _cr(lo, hi, n):
    m = (lo + hi) / 2
    return m, _ub(np.maximum(hi - m, m - lo), n)


def _chain(terms, up):
    """A sum rounded outward after every addition."""
    acc = terms[0]
    for t in terms[1:]:
        acc = _up(acc + t) if up else _dn(acc + t)
    return acc


def _k(v, shape) -> I:
    """The constant v as an interval batch, rounded outward."""
    v = np.float64(v)
    return I(np.full(shape, _dn(v)), np.full(shape, _up(v)))


@dataclass
class _Lin:
    """An own affine-arithmetic value {c + g . w + r : |w_k| <= 1, r in [r.lo, r.hi]}, a batch
    (the mathematics of `safedoa.affine`, written again over `I` and numpy)."""

    c: np.ndarray
    g: np.ndarray
    r: I

    def rad(self):
        return _ub(np.abs(self.g).sum(-1), self.g.shape[-1])

    def lin(self) -> I:
        R = self.rad()
        return I(_dn(self.c - R, 2), _up(self.c + R, 2))

    def range(self) -> I:
        return self.lin() + self.r

    def __add__(self, o):
        c, g = self.c + o.c, self.g + o.g
        e = _ub(_EPS * (np.abs(c) + np.abs(g).sum(-1)), g.shape[-1])
        return _Lin(c, g, self.r + o.r + I(-e, e))

    def __mul__(self, o):
        p = self.g.shape[-1]
        c = self.c * o.c
        g = self.c[:, None] * o.g + o.c[:, None] * self.g
        e = _ub(_EPS * np.abs(c) + 4 * _EPS * (np.abs(self.c)[:, None] * np.abs(o.g)
                                               + np.abs(o.c)[:, None] * np.abs(self.g)).sum(-1), p)
        RR = _ub(self.rad() * o.rad(), p)
        slack = _ub((2 * p + 8) * _EPS * RR, p)
        if o is self:  # (g . w)^2 in [0, R^2]
            quad = I(np.zeros_like(c), RR)
        else:
            pr = self.g * o.g
            off = RR - np.abs(pr).sum(-1)
            quad = I(np.minimum(pr, 0).sum(-1) - off - slack, np.maximum(pr, 0).sum(-1) + off + slack)
        return _Lin(c, g, quad + self.lin() * o.r + o.range() * self.r + I(-e, e))

    def where(self, mask, o):
        return _Lin(np.where(mask, self.c, o.c), np.where(mask[:, None], self.g, o.g),
                    I(np.where(mask, self.r.lo, o.r.lo), np.where(mask, self.r.hi, o.r.hi)))

    @staticmethod
    def of(iv: I, p):
        """An interval as a value with no linear part."""
        z = np.zeros_like(iv.lo)
        return _Lin(z, np.zeros(z.shape + (p,)), I(np.nan_to_num(iv.lo, nan=-_INF), np.nan_to_num(iv.hi, nan=_INF)))

    def phi(self, f0: I, f1: I, f2, fn):
        """fn(self) by Taylor about c with the Lagrange remainder: f0, f1 enclose fn(c) and
        fn'(c), f2(J) encloses fn'' on the interval J, fn(J) is the fallback."""
        p, rng = self.g.shape[-1], self.range()
        c0, e0 = _cr(f0.lo, f0.hi, 1)
        m1, r1 = _cr(f1.lo, f1.hi, 1)
        g = m1[:, None] * self.g
        R = self.rad()
        e = _ub(e0 + r1 * R + _EPS * np.abs(g).sum(-1), p)
        D = _ub(R + np.maximum(np.abs(self.r.lo), np.abs(self.r.hi)), 1)
        with np.errstate(invalid="ignore", over="ignore"):
            hull = I(np.minimum(rng.lo, self.c), np.maximum(rng.hi, self.c))  # xi between c and x
            t = f2(hull) * I(np.zeros_like(D), _ub(D * D, 1))
            out = _Lin(c0, g, f1 * self.r + I(t.lo / 2, t.hi / 2) + I(-e, e))
        ok = np.isfinite(out.r.lo) & np.isfinite(out.r.hi) & np.isfinite(c0) & np.isfinite(g).all(-1)
        return out if ok.all() else out.where(ok, _Lin.of(fn(rng), p))


def _lin_power(a: _Lin, k: int) -> _Lin:
    shape = a.c.shape
    if k == 0:
        return _Lin(np.ones(shape), np.zeros_like(a.g), I(np.zeros(shape), np.zeros(shape)))
    if k == 1:
        return a
    if k == 2:
        return a * a
    pc = I(a.c, a.c)
    return a.phi(pc.power(k), _k(k, shape) * pc.power(k - 1), lambda J: _k(k * (k - 1), shape) * J.power(k - 2),
                 lambda J: J.power(k))


def _lin_sqrt(a: _Lin) -> _Lin:
    shape, pc = a.c.shape, I(a.c, a.c)
    s = pc.mono(np.sqrt)
    return a.phi(s, _k(0.5, shape) * s.recip(), lambda J: _k(-0.25, shape) * J.mono(np.sqrt).power(3).recip(),
                 lambda J: J.mono(np.sqrt))


def _lin_fn(name: str, a: _Lin) -> _Lin:
    """exp, log, tanh, atan, sin, cos and Abs of an own affine value."""
    shape, pc, one = a.c.shape, I(a.c, a.c), _k(1.0, a.c.shape)
    if name == "sqrt":
        return _lin_sqrt(a)
    if name == "exp":
        e = pc.mono(np.exp)
        return a.phi(e, e, lambda J: J.mono(np.exp), lambda J: J.mono(np.exp))
    if name == "log":
        return a.phi(pc.mono(np.log), pc.recip(), lambda J: -J.power(2).recip(), lambda J: J.mono(np.log))
    if name == "tanh":
        t = pc.mono(np.tanh)
        return a.phi(t, one - t.power(2), lambda J: _k(-2.0, shape) * J.mono(np.tanh) * (one - J.mono(np.tanh).power(2)),
                     lambda J: J.mono(np.tanh))
    if name == "atan":
        return a.phi(pc.mono(np.arctan), (one + pc.power(2)).recip(),
                     lambda J: _k(-2.0, shape) * J * (one + J.power(2)).power(2).recip(), lambda J: J.mono(np.arctan))
    if name in ("sin", "cos"):
        s, c = (0.0, np.pi / 2) if name == "sin" else (np.pi / 2, np.pi)  # cos' = -sin = sin(x + pi)
        return a.phi(pc.sincos(s), pc.sincos(c), lambda J: -J.sincos(s), lambda J: J.sincos(s))
    rng = a.range()  # Abs
    neg = _Lin(-a.c, -a.g, -a.r)
    out = a.where(rng.lo >= 0, neg)
    across = ~((rng.lo >= 0) | (rng.hi <= 0))
    return out.where(~across, _Lin.of(rng.abs(), a.g.shape[-1]))


class _LINS:
    """How `_compile` evaluates with own affine values `_Lin`."""

    what = "affine"

    @staticmethod
    def const(c):  # the exact number lies in [_dn(c), _up(c)], as for intervals
        def const(env, p):
            N = len(next(iter(env.values())).c)
            return _Lin(np.full(N, c), np.zeros((N, p)), I(np.full(N, _dn(_dn(c) - c)), np.full(N, _up(_up(c) - c))))
        return const

    power = staticmethod(lambda v, k: _lin_power(v, k))
    recip = staticmethod(lambda v: _lin_power(v, -1))
    fn = staticmethod(lambda name, v: _lin_fn(name, v))


_LIN_COMPILED: dict = {}


def _lin_eval(expr, env, p):
    """The own affine-arithmetic value of a sympy expression (its tree compiled once)."""
    fn = _LIN_COMPILED.get(expr)
    if fn is None:
        fn = _LIN_COMPILED[expr] = _compile(expr, _LINS)
    return fn(env, p)


def _qr(H) -> I:
    """Own interval of u^T H u over the cube [-1, 1]^m, H a stack (N, m, m) of symmetric
    matrices: H_ii u_i^2 in [min(H_ii, 0), max(H_ii, 0)], the other terms in +-|H_ij|."""
    m = H.shape[-1]
    d = np.diagonal(H, axis1=-2, axis2=-1)
    mag = np.abs(H).sum((-2, -1))
    off = mag - np.abs(d).sum(-1)
    s = _ub((2 * m * m + 8) * _EPS * mag, m * m)
    return I(np.minimum(d, 0).sum(-1) - off - s, np.maximum(d, 0).sum(-1) + off + s)


@dataclass
class _Quad:
    """An own second-order value {c + g . w + u^T H u + r : |w_k| <= 1, r in [r.lo, r.hi]},
    u the first m symbols of w (the mathematics of `safedoa.taylor2`, written again over `I`
    and numpy)."""

    c: np.ndarray
    g: np.ndarray
    H: np.ndarray
    r: I

    def rad(self):
        return _ub(np.abs(self.g).sum(-1), self.g.shape[-1])

    def poly(self) -> I:
        R = self.rad()
        return I(_dn(self.c - R, 2), _up(self.c + R, 2)) + _qr(self.H)

    def range(self) -> I:
        return self.poly() + self.r

    def _n(self):
        return self.g.shape[-1] + self.H.shape[-1] ** 2

    def __add__(self, o):
        c, g, H = self.c + o.c, self.g + o.g, self.H + o.H
        e = _ub(_EPS * (np.abs(c) + np.abs(g).sum(-1) + np.abs(H).sum((-2, -1))), self._n())
        return _Quad(c, g, H, self.r + o.r + I(-e, e))

    def scale(self, k: I):
        """k self for an interval k: about its centre, the rest on the range."""
        m, rr = _cr(k.lo, k.hi, 1)
        c, g, H = m * self.c, m[:, None] * self.g, m[:, None, None] * self.H
        e = _ub(_EPS * (np.abs(c) + np.abs(g).sum(-1) + np.abs(H).sum((-2, -1))), self._n())
        return _Quad(c, g, H, I(m, m) * self.r + I(-rr, rr) * self.range() + I(-e, e))

    def __mul__(self, o):
        p, m = self.g.shape[-1], self.H.shape[-1]
        ca, cb = self.c, o.c
        ua, ub, wa, wb = self.g[..., :m], o.g[..., :m], self.g[..., m:], o.g[..., m:]
        c = ca * cb
        g = ca[:, None] * o.g + cb[:, None] * self.g
        uu = ua[:, :, None] * ub[:, None, :]
        H = ca[:, None, None] * o.H + cb[:, None, None] * self.H + (uu + np.swapaxes(uu, 1, 2)) / 2
        e = _ub(_EPS * np.abs(c)
                + 4 * _EPS * (np.abs(ca)[:, None] * np.abs(o.g) + np.abs(cb)[:, None] * np.abs(self.g)).sum(-1)
                + 5 * _EPS * (np.abs(ca)[:, None, None] * np.abs(o.H) + np.abs(cb)[:, None, None] * np.abs(self.H)
                              + np.abs(uu)).sum((-2, -1)), self._n())
        Rw = [_ub(np.abs(v).sum(-1), p) for v in (wa, wb)]
        Ru = [_ub(np.abs(v).sum(-1), m) for v in (ua, ub)]
        RR = _ub(Rw[0] * Rw[1], p)
        if o is self:  # (g_w . w)^2 in [0, R^2]
            ww = I(np.zeros_like(c), RR)
        else:
            pr = wa * wb
            off, slack = RR - np.abs(pr).sum(-1), _ub((2 * p + 8) * _EPS * RR, p)
            ww = I(np.minimum(pr, 0).sum(-1) - off - slack, np.maximum(pr, 0).sum(-1) + off + slack)
        uw = _ub(Ru[0] * Rw[1] + Rw[0] * Ru[1], 2)
        la, lb = I(-self.rad(), self.rad()), I(-o.rad(), o.rad())
        qa, qb = _qr(self.H), _qr(o.H)
        rest = ww + I(-uw, uw) + (la + qa) * qb + qa * lb + self.poly() * o.r + o.range() * self.r
        return _Quad(c, g, H, rest + I(-e, e))

    def where(self, mask, o):
        return _Quad(np.where(mask, self.c, o.c), np.where(mask[:, None], self.g, o.g),
                     np.where(mask[:, None, None], self.H, o.H),
                     I(np.where(mask, self.r.lo, o.r.lo), np.where(mask, self.r.hi, o.r.hi)))

    def first(self) -> _Lin:
        return _Lin(self.c, self.g, self.r + _qr(self.H))

    @staticmethod
    def of(v: _Lin, m):
        return _Quad(v.c, v.g, np.zeros(v.c.shape + (m, m)), v.r)

    def phi(self, f0: I, f1: I, f2: I, f3, fn):
        """fn(self) by Taylor to second order about c with the third-order Lagrange
        remainder f3(hull) [d]^3 / 6: f0, f1, f2 enclose fn, fn', fn'' at c, f3(J) encloses
        fn''' on J, and fn(J) is the fallback."""
        m, rng = self.H.shape[-1], self.range()
        d = _Quad(np.zeros_like(self.c), self.g, self.H, self.r)
        s = d.scale(f1) + (d * d).scale(I(f2.lo / 2, f2.hi / 2))
        c0, e0 = _cr(f0.lo, f0.hi, 1)
        c = c0 + s.c
        e = _ub(_EPS * np.abs(c), 1)
        with np.errstate(invalid="ignore", over="ignore"):
            hull = I(np.minimum(rng.lo, self.c), np.maximum(rng.hi, self.c))
            t = f3(hull) * d.range().power(3)
            E = _ub(e0 + e, 1)
            out = _Quad(c, s.g, s.H, s.r + I(_dn(t.lo / 6), _up(t.hi / 6)) + I(-E, E))
        ok = np.isfinite(out.r.lo) & np.isfinite(out.r.hi) & np.isfinite(c) & np.isfinite(s.g).all(-1) \
            & np.isfinite(s.H).all((-2, -1))
        return out if ok.all() else out.where(ok, _Quad.of(_Lin.of(fn(rng), self.g.shape[-1]), m))


def _quad_fn(name: str, a: _Quad) -> _Quad:
    """Own second-order sqrt, exp, log, sin and cos; tanh, atan and Abs in first order
    (`_lin_fn`)."""
    shape, pc = a.c.shape, I(a.c, a.c)
    if name == "sqrt":
        s = pc.mono(np.sqrt)
        return a.phi(s, _k(0.5, shape) * s.recip(), _k(-0.25, shape) * s.power(3).recip(),
                     lambda J: _k(0.375, J.lo.shape) * J.mono(np.sqrt).power(5).recip(), lambda J: J.mono(np.sqrt))
    if name == "exp":
        e = pc.mono(np.exp)
        return a.phi(e, e, e, lambda J: J.mono(np.exp), lambda J: J.mono(np.exp))
    if name == "log":
        return a.phi(pc.mono(np.log), pc.recip(), -pc.power(2).recip(),
                     lambda J: _k(2.0, J.lo.shape) * J.power(3).recip(), lambda J: J.mono(np.log))
    if name in ("sin", "cos"):
        s, c = (0.0, np.pi / 2) if name == "sin" else (np.pi / 2, np.pi)  # cos' = -sin = sin(x + pi)
        return a.phi(pc.sincos(s), pc.sincos(c), -pc.sincos(s), lambda J: -J.sincos(c), lambda J: J.sincos(s))
    return _Quad.of(_lin_fn(name, a.first()), a.H.shape[-1])


def _quad_power(a: _Quad, k: int) -> _Quad:
    shape, pc = a.c.shape, I(a.c, a.c)
    if k == 0:
        return _Quad(np.ones(shape), np.zeros_like(a.g), np.zeros_like(a.H), I(np.zeros(shape), np.zeros(shape)))
    if k == 1:
        return a
    if k == 2:
        return a * a
    return a.phi(pc.power(k), _k(k, shape) * pc.power(k - 1), _k(k * (k - 1), shape) * pc.power(k - 2),
                 lambda J: _k(k * (k - 1) * (k - 2), J.lo.shape) * J.power(k - 3), lambda J: J.power(k))


class _QUADS:
    """How `_compile` evaluates with own second-order values `_Quad` (ctx: (p, m))."""

    what = "second-order"

    @staticmethod
    def const(c):
        def const(env, ctx):
            N, (p, m) = len(next(iter(env.values())).c), ctx
            return _Quad(np.full(N, c), np.zeros((N, p)), np.zeros((N, m, m)),
                         I(np.full(N, _dn(_dn(c) - c)), np.full(N, _up(_up(c) - c))))
        return const

    power = staticmethod(lambda v, k: _quad_power(v, k))
    recip = staticmethod(lambda v: _quad_power(v, -1))
    fn = staticmethod(lambda name, v: _quad_fn(name, v))


_QUAD_COMPILED: dict = {}


def _quad_eval(expr, env, p, m):
    """The own second-order value of a sympy expression (its tree compiled once)."""
    fn = _QUAD_COMPILED.get(expr)
    if fn is None:
        fn = _QUAD_COMPILED[expr] = _compile(expr, _QUADS)
    return fn(env, (p, m))


@dataclass
class Taylor:
    """Own affine enclosures {c + A u + Q s : |u| <= 1, s in [slo, shi]} (first-order Taylor
    models with the remainder kept in an orthogonal frame, Lohner's QR method), or with H
    second-order ones {c + A u + (u^T H_i u)_i + Q s}: the same mathematics as the
    growth's, written again over `_eval` and numpy."""

    c: np.ndarray
    A: np.ndarray
    Q: np.ndarray
    slo: np.ndarray
    shi: np.ndarray
    H: np.ndarray | None = None

    @classmethod
    def of_boxes(cls, lo, hi):
        N, n = lo.shape
        e = 2 * _EPS * np.maximum(np.abs(lo), np.abs(hi)) + _TINY
        h = (hi - lo) / 2
        return cls((lo + hi) / 2, h[:, :, None] * np.eye(n), np.tile(np.eye(n), (N, 1, 1)), -e, e.copy())

    def take(self, k):
        return Taylor(self.c[k], self.A[k], self.Q[k], self.slo[k], self.shi[k], None if self.H is None else self.H[k])

    def _with_quad(self, y, rad):
        """y and rad widened by the box of the quadratic parts (unchanged without H)."""
        if self.H is None:
            return y, rad
        N, n = self.c.shape
        q = _qr(self.H.reshape(N * n, n, n))
        qm, qr = _cr(q.lo.reshape(N, n), q.hi.reshape(N, n), n)
        y = y + qm
        return y, _ub(rad + qr + _EPS * np.abs(y), n)

    def _y(self):
        """Centre and radius of a box holding Q S (and the quadratic parts, with H)."""
        n = self.c.shape[1]
        sm, sr = _cr(self.slo, self.shi, n)
        ym, eym = _apply(self.Q, sm)
        return self._with_quad(ym, _ub(_apply(np.abs(self.Q), sr)[0] + eym, n))

    def box(self):
        n = self.c.shape[1]
        sm, sr = _cr(self.slo, self.shi, n)
        y, ey = _apply(self.Q, sm)
        y, rad = self._with_quad(y, _ub(np.abs(self.A).sum(-1) + _apply(np.abs(self.Q), sr)[0] + ey, n))
        lo, hi = _chain([self.c, y, -rad], False), _chain([self.c, y, rad], True)
        return np.where(np.isnan(lo), -_INF, lo), np.where(np.isnan(hi), _INF, hi)

    def vmax(self, P):
        """Above x^T P x on the enclosure (P positive semi-definite; its maximum is at a
        vertex of the u-cube, plus a point of the box enclosure of Q S and of the quadratic
        parts)."""
        N, n = self.c.shape
        v = np.array([[(k >> d & 1) * 2.0 - 1 for d in range(n)] for k in range(2 ** n)])
        yq, yr = self._y()
        q = (self.c + yq)[:, None, :] + np.einsum("bij,kj->bki", self.A, v)
        r = _ub(yr[:, None] + ((n + 2) * _EPS * np.abs(self.A).sum(-1))[:, None]
                + 2 * _EPS * (np.abs(self.c) + np.abs(yq))[:, None] + 2 * _EPS * np.abs(q), n)
        Pa = np.abs(P)
        Pq = q @ P.T
        out = (q * Pq).sum(-1) + (2 * n + 4) * _EPS * ((np.abs(q) @ Pa.T) * np.abs(q)).sum(-1) \
            + 2 * ((np.abs(Pq) + (n + 2) * _EPS * (np.abs(q) @ Pa.T)) * r).sum(-1) + ((r @ Pa.T) * r).sum(-1)
        out = _ub(out, 4 * n).max(1)
        return np.where(np.isnan(out), _INF, out)


class Reach:
    """Own enclosures of f^j over boxes: the natural extension of each step intersected with
    the mean-value form of that step about the centre of its box, with the mean-value
    form of f^j, f^j(c) + J_j (B - c), J_j the interval product of the Jacobian enclosures
    along the step enclosures, and with the hull of the affine enclosure (`Taylor`, of
    first or second `order`)."""

    def __init__(self, checker: Checker, affine: bool = True, order: int = 1):
        if order not in (1, 2):
            raise ValueError(f"check: the Taylor order of the affine form is 1 or 2, got {order}")
        self.c = checker
        self.affine = affine
        self.order = order

    def safe(self, lo, hi):
        ok = np.ones(len(lo), bool)
        for j in range(len(self.c.g)):
            ok &= self.c.bounds(f"g{j}", lo, hi).hi < 1
        return ok

    def _theta(self, N) -> dict:
        """The disturbances as interval batches: a fresh theta in Theta at every step."""
        return {t: I(np.full(N, float(lo)), np.full(N, float(hi))) for t, lo, hi in self.c.theta}

    def taylor_step(self, t: Taylor) -> Taylor:
        """f over the set t in own affine arithmetic (`_Lin`): x = x0 + A u + (Q diag(r)) w,
        x0 = c + Q m, S = m + [-r, r]; the part in u is the new A, T w + e goes into the new
        frame (with disturbances, each theta = its centre + its radius times a new symbol, whose
        coefficients go there too)."""
        n, N, p = t.c.shape[1], len(t.c), len(self.c.theta)
        sm, sr = _cr(t.slo, t.shi, n)
        y, ey = _apply(t.Q, sm)
        x0 = t.c + y
        Gq = t.Q * sr[:, None, :]
        e0 = _ub(ey + _EPS * np.abs(x0) + _EPS * np.abs(Gq).sum(-1), n)
        G = np.concatenate([t.A, Gq, np.zeros((N, n, p))], 2)
        tc = np.array([(lo + hi) / 2 for _, lo, hi in self.c.theta])
        tr = _ub(np.array([max(hi - c, c - lo) for (_, lo, hi), c in zip(self.c.theta, tc)]), 1)
        te = _EPS * np.abs(tc) + _TINY
        Gt = np.concatenate([np.zeros((N, p, 2 * n)), np.tile(np.diag(tr).reshape(1, p, p), (N, 1, 1))], 2)             if p else None
        syms = [*self.c.states, *(s for s, _, _ in self.c.theta)]
        if self.order == 2:
            H = t.H if t.H is not None else np.zeros((N, n, n, n))
            vals = [_Quad(x0[:, i], G[:, i], H[:, i], I(-e0[:, i], e0[:, i])) for i in range(n)] \
                + [_Quad(np.full(N, tc[k]), Gt[:, k], np.zeros((N, n, n)), I(np.full(N, -te[k]), np.full(N, te[k])))
                   for k in range(p)]
            F = [_quad_eval(fi, dict(zip(syms, vals)), 2 * n + p, n) for fi in self.c.f]
        else:
            vals = [_Lin(x0[:, i], G[:, i], I(-e0[:, i], e0[:, i])) for i in range(n)] \
                + [_Lin(np.full(N, tc[k]), Gt[:, k], I(np.full(N, -te[k]), np.full(N, te[k]))) for k in range(p)]
            F = [_lin_eval(fi, dict(zip(syms, vals)), 2 * n + p) for fi in self.c.f]
        c1 = np.stack([v.c for v in F], 1)
        Gf = np.stack([v.g for v in F], 1)
        A1, T = Gf[:, :, :n], Gf[:, :, n:]
        eplo, ephi = np.stack([v.r.lo for v in F], 1), np.stack([v.r.hi for v in F], 1)
        order = np.argsort(-np.linalg.norm(T, axis=1), axis=1, kind="stable")
        Wm = np.take_along_axis(T, order[:, None, :], 2)  # n x (n + p): its QR's Q is n x n
        Q1 = np.linalg.qr(np.nan_to_num(Wm))[0]
        Qi = np.swapaxes(Q1, 1, 2)
        Pm, eP = _prod(Qi, Q1)
        theta = _ub(_ub(np.abs(np.eye(n) - Pm) + eP, n).sum(-1).max(-1), n)
        K, eK = _prod(Qi, T)
        em, er = _cr(eplo, ephi, n)
        ze, eze = _apply(Qi, em)
        zr = _ub((np.abs(K) + eK).sum(-1) + _apply(np.abs(Qi), er)[0] + eze, n)
        big = _ub((np.abs(T).sum(-1) + np.abs(em) + er).max(-1), n)
        qn = _ub(np.abs(Qi).sum(-1).max(-1), n)
        with np.errstate(invalid="ignore", over="ignore"):
            neu = np.where(theta < 0.5, _ub(theta / (1 - theta), n) * qn * big * (1 + 8 * _EPS), _INF)
            zr = _ub(zr + neu[:, None], n)
            slo, shi = _chain([ze, -zr], False), _chain([ze, zr], True)
        bad = ~(np.isfinite(slo) & np.isfinite(shi)).all(1)
        H1 = np.stack([v.H for v in F], 1) if self.order == 2 else None
        return Taylor(c1, A1, Q1, np.where(bad[:, None], -_INF, slo), np.where(bad[:, None], _INF, shi), H1)

    def run(self, lo, hi, steps, P=None):
        """(X_j as (lo, hi), whether B and X_1 .. X_(j-1) are inside S, and a bound of
        x^T P x on the affine enclosure of f^j(B), inf without P) for each box, j its
        entry of `steps` (an array, or one count for all): the boxes step together, and
        each leaves when it has made its steps."""
        n, N = lo.shape[1], len(lo)
        steps = np.broadcast_to(np.asarray(steps, np.int64), (N,))
        L, U, ok = lo.copy(), hi.copy(), self.safe(lo, hi)  # the boxes with 0 steps: B itself
        vmax = np.full(N, _INF)
        c = (lo + hi) / 2
        r = [I(_dn(lo[:, d] - c[:, d]), _up(hi[:, d] - c[:, d])) for d in range(n)]
        J = [[I(np.full(N, float(i == k)), np.full(N, float(i == k))) for k in range(n)] for i in range(n)]
        C = [I(c[:, d].copy(), c[:, d].copy()) for d in range(n)]
        X = [I(lo[:, d].copy(), hi[:, d].copy()) for d in range(n)]
        act, safe = np.nonzero(steps > 0)[0], ok[steps > 0]  # the boxes still stepping
        r, J, C, X = _take(r, act), [_take(row, act) for row in J], _take(C, act), _take(X, act)
        tm = Taylor.of_boxes(lo[act], hi[act]) if self.affine else None
        for j in range(1, int(steps.max(initial=0)) + 1):
            shape = (len(act),)
            th = self._theta(len(act))
            env = {s: X[i] for i, s in enumerate(self.c.states)} | th
            F = [_eval(fi, env, shape) for fi in self.c.f]
            D = [[_eval(e, env, shape) for e in row] for row in self.c.Df]
            J = [[_dot([D[i][k] for k in range(n)], [J[k][q] for k in range(n)]) for q in range(n)] for i in range(n)]
            C = [_eval(fi, {s: C[i] for i, s in enumerate(self.c.states)} | th, shape) for fi in self.c.f]
            # one step's mean-value form about the centre m of X: f(m) + [Df](X) (X - m)
            m = [I((v.lo + v.hi) / 2, (v.lo + v.hi) / 2) for v in X]
            Fm = [_eval(fi, {s: m[i] for i, s in enumerate(self.c.states)} | th, shape) for fi in self.c.f]
            dm = [I(_dn(v.lo - w.lo), _up(v.hi - w.lo)) for v, w in zip(X, m)]
            X = [_meet(_meet(F[i], C[i] + _dot(J[i], r)), Fm[i] + _dot(D[i], dm)) for i in range(n)]
            if tm is not None:
                tm = self.taylor_step(tm)
                tlo, thi = tm.box()
                X = [_meet(X[i], I(tlo[:, i], thi[:, i])) for i in range(n)]
            Xlo, Xhi = _stack(X)
            last = steps[act] == j
            L[act[last]], U[act[last]], ok[act[last]] = Xlo[last], Xhi[last], safe[last]
            if tm is not None and P is not None and last.any():
                vmax[act[last]] = tm.take(last).vmax(P)
            go = np.nonzero(~last)[0]
            if len(go) == 0:
                break
            act, safe = act[go], safe[go] & self.safe(Xlo[go], Xhi[go])
            r, J, C, X = _take(r, go), [_take(row, go) for row in J], _take(C, go), _take(X, go)
            tm = tm.take(go) if tm is not None else None
        return (L, U), ok, vmax


def _take(v: list, k) -> list:
    """The rows k of each interval batch in v."""
    return [I(t.lo[k], t.hi[k]) for t in v]


def _dot(a: list, b: list) -> I:
    out = a[0] * b[0]
    for x, y in zip(a[1:], b[1:]):
        out = out + x * y
    return out


def _edges(lo, hi, k):
    e = lo + (hi - lo) * (np.arange(k + 1, dtype=np.float64) / k)
    e[0], e[-1] = lo, hi
    return e


def _table(marks):
    S = marks.astype(np.int64)
    for d in range(S.ndim):
        S = np.concatenate([np.zeros_like(S.take([0], axis=d)), S.cumsum(d)], axis=d)
    return S


def _covered(S, edges, L, U):
    """Are all grid cells that meet the boxes [L, U] marked? (S: summed-area table)"""
    n = len(edges)
    i0 = np.stack([np.clip(np.searchsorted(edges[d], L[:, d], "right") - 1, 0, len(edges[d]) - 2) for d in range(n)], 1)
    i1 = np.stack([np.clip(np.searchsorted(edges[d], U[:, d], "left") - 1, 0, len(edges[d]) - 2) for d in range(n)], 1)
    total = np.zeros(len(L), np.int64)
    for corner in range(2 ** n):
        idx = tuple(np.where(corner >> d & 1, i1[:, d] + 1, i0[:, d]) for d in range(n))
        total += (-1) ** (n - bin(corner).count("1")) * S[idx]
    return total == np.prod(i1 - i0 + 1, 1)


def _reaches(reach: Reach, steps, S, edges, lo_X, hi_X, core, P, c2):
    """The test of cells with steps j (their entries of `steps`): B and [f^i](B), i < j, in S;
    [f^j](B) in X and covered by the marked cells (table S) or inside the core (its box, or
    its affine enclosure inside {V_P <= c2})."""
    def test(blo, bhi, own):
        (L, U), ok, vmax = reach.run(blo, bhi, steps[own], P)
        ok &= np.all((L >= lo_X) & (U <= hi_X) & (L <= U), 1)
        idx = ok.nonzero()[0]
        hit = _covered(S, edges, L[idx], U[idx]) | (vmax[idx] <= c2)
        rest = idx[~hit]
        if len(rest):
            hit[~hit] = core(L[rest], U[rest])
        ok[idx] = hit
        return ok
    return test


def _fine_mask(index, shape, s: int, D: int, values=True, fill=False) -> np.ndarray:
    """The cells `index` of the grid shape * 2^s as a mask of the grid shape * 2^D (or, with
    `values`, those values there and `fill` elsewhere)."""
    m = np.full(int(np.prod(shape)) << (len(shape) * s), fill, np.asarray(values).dtype)
    m[index] = values
    m = m.reshape([k << s for k in shape])
    for d in range(len(shape)):
        m = m.repeat(2 ** (D - s), axis=d)
    return m


CELLS_PER_TASK = 5 * CHUNK  # cells of a round re-proved by one task on a cluster (as LEAVES_PER_TASK)


@dataclass(frozen=True)
class GrownCells:
    """What the re-proof of the grown cells reads: the growth's grid over the box X (`lo_X`,
    `hi_X`), its cells (flat `index` on the grid shape * 2^`splits`, `rounds`, `steps`), the
    core {V_P <= c2} ∪ {x in X : W_N <= w2} (`has_W`) ∪ {x in X : L <= level}, and the
    enclosures' form (`affine`, `order`)."""

    shape: tuple
    lo_X: np.ndarray
    hi_X: np.ndarray
    index: np.ndarray
    rounds: np.ndarray
    steps: np.ndarray
    splits: np.ndarray
    P: np.ndarray
    c2: float
    w2: float
    has_W: bool
    level: float | None
    affine: bool
    order: int

    @property
    def D(self) -> int:
        return int(self.splits.max()) if len(self.splits) else 0

    def boxes(self, sel):
        """(lo, hi) of the cells `sel`."""
        n, lo, hi = len(self.shape), np.zeros((len(sel), len(self.shape))), np.zeros((len(sel), len(self.shape)))
        for t in np.unique(self.splits[sel]):
            k = self.splits[sel] == t
            sub = np.stack(np.unravel_index(self.index[sel[k]], [m << int(t) for m in self.shape]), 1)
            e = [_edges(self.lo_X[d], self.hi_X[d], self.shape[d] << int(t)) for d in range(n)]
            lo[k] = np.stack([e[d][sub[:, d]] for d in range(n)], 1)
            hi[k] = np.stack([e[d][sub[:, d] + 1] for d in range(n)], 1)
        return lo, hi

    @cached_property
    def round_of(self) -> np.ndarray:
        """The round of the cell over each cell of the finest grid (-1: none; cells do not
        overlap), worked out once for all the rounds' marks."""
        out = np.full([k << self.D for k in self.shape], -1, np.int64)
        for t in np.unique(self.splits):
            sel = self.splits == t
            out = np.maximum(out, _fine_mask(self.index[sel], self.shape, int(t), self.D, self.rounds[sel], -1))
        return out

    def marks(self, r: int) -> np.ndarray:
        """The cells of the rounds before r, as a mask of the finest grid."""
        return (self.round_of >= 0) & (self.round_of < r)


def prove_cells(checker: Checker, cells: GrownCells, r: int, sel, depth: int, budget: int, tick=None):
    """Re-prove the cells `sel`, all of round r: round 0 inside the core; round r >= 1 with
    steps j in S, so their enclosures [f^i] for i < j, and [f^j] in X and in the core or in
    the cells of rounds < r. Returns the position (in `cells`) of the first cell not re-proved,
    or None. Depends on the cells of earlier rounds only through their record, so rounds and
    parts of a round can be re-proved in any order, or at once on a cluster."""
    n = len(cells.shape)

    def core(L, U):  # the boxes lie in X (the callers make sure of it)
        ok = checker.bounds("V", L, U).hi <= cells.c2
        for name, top in (("W", cells.w2 if cells.has_W else None), ("L", cells.level)):
            if top is not None and not ok.all():
                rest = ~ok
                ok[rest] = checker.bounds(name, L[rest], U[rest]).hi <= top
        return ok

    if r == 0:
        test = lambda blo, bhi, own: core(blo, bhi)  # noqa: E731
    else:
        fine = [_edges(cells.lo_X[d], cells.hi_X[d], cells.shape[d] << cells.D) for d in range(n)]
        reach = Reach(checker, affine=cells.affine, order=cells.order)
        test = _reaches(reach, cells.steps[sel], _table(cells.marks(r)), fine, cells.lo_X, cells.hi_X, core,
                        cells.P, cells.c2)
    k = prove(test, *cells.boxes(sel), depth, budget, tick=tick)
    return None if k is None else int(sel[k])


def check_cells(checker: Checker, cert: dict, box, index, rounds, steps, has_W: bool, depth: int = 16,
                budget: int = 2048, level: float | None = None, splits=None, tick=None, cluster=None) -> dict:
    """Re-validate the grown cells round by round (`prove_cells`; the core also
    {x in X : L(x) <= level} with a certified Lyapunov level). A cell split s times
    (`splits`) is a cell of the grid shape * 2^s over the box X (`box`, the statement's); no
    two cells overlap. With a `cluster` (`safedoa.cluster.Cluster`), the rounds' parts of at
    most `CELLS_PER_TASK` cells are re-proved on its workers, the same proofs. Returns
    {"ok": bool, "cells": count, "reason": ...}. `tick(k)`: told as k more cells are re-proved."""
    g = cert["growth"]
    shape, box = tuple(g["shape"]), np.array(box, float)
    n = len(shape)
    out = {"ok": False, "cells": int(len(index))}
    splits = np.zeros(len(index), np.int64) if splits is None else np.asarray(splits, np.int64)
    if not (len(index) == len(rounds) == len(steps) == len(splits)) \
            or np.any(splits < 0) or np.any(splits > g.get("split", 0)):
        out["reason"] = "cell arrays differ in length, or a cell's splits are out of range"
        return out
    if g.get("order", 1) not in (1, 2):
        out["reason"] = f"the growth's Taylor order is 1 or 2, not {g.get('order')!r}"
        return out
    D = int(splits.max()) if len(splits) else 0
    size = np.array([int(np.prod(shape)) << (n * int(t)) for t in splits])
    if np.any(index < 0) or np.any(index >= size):
        out["reason"] = "a cell index is not a cell of its grid"
        return out
    if np.any(rounds < 0) or np.any(steps < 0) or np.any(steps > g["steps"]) or np.any((rounds == 0) != (steps == 0)):
        out["reason"] = "a cell's round or steps are out of range"
        return out
    count = np.zeros([k << D for k in shape], np.int8)
    for t in np.unique(splits):
        sel = splits == t
        if len(np.unique(index[sel])) != int(sel.sum()):
            out["reason"] = "a cell is recorded twice"
            return out
        count += _fine_mask(index[sel], shape, int(t), D)
    if count.max(initial=0) > 1:
        out["reason"] = "cells overlap (a cell recorded beside one of its children)"
        return out
    del count
    cells = GrownCells(shape, box[:, 0], box[:, 1], np.asarray(index, np.int64), np.asarray(rounds, np.int64),
                       np.asarray(steps, np.int64), splits, np.array(cert["P"], float), cert["c2_quadratic"],
                       cert["w2"], has_W, level, g.get("affine", False), g.get("order", 1))
    order = np.argsort(cells.rounds, kind="stable")
    parts = []
    for r in np.unique(cells.rounds):
        sel = order[cells.rounds[order] == r]
        sel = sel[np.argsort(cells.steps[sel], kind="stable")]  # parts of like steps: none waits on a long one
        step = CELLS_PER_TASK if cluster is not None else len(sel)
        parts += [(int(r), sel[a:a + step]) for a in range(0, len(sel), step)]
    if cluster is None:
        bad = (prove_cells(checker, cells, r, sel, depth, budget, tick) for r, sel in parts)
    else:
        on = cluster.scatter((checker, cells))
        bad = cluster.map(_prove_part, [(on, r, sel, depth, budget) for r, sel in parts],
                          sizes=[len(sel) for _, sel in parts], tick=tick, window=2 * cluster.workers)
    i = next((k for k in bad if k is not None), None)  # the first cell not re-proved, in the order of rounds
    if i is not None:
        lo, hi = cells.boxes(np.array([i]))
        out["reason"] = (f"cell {int(index[i])} (split {int(splits[i])}, round {int(rounds[i])}, "
                         f"{int(steps[i])} steps) {lo[0].tolist()} .. {hi[0].tolist()} is not re-proved")
        return out
    out["ok"] = True
    return out


def _prove_part(on, r, sel, depth, budget):
    checker, cells = on
    with np.errstate(over="ignore", invalid="ignore"):  # as `check_certificate`, on a worker
        return prove_cells(checker, cells, r, sel, depth, budget)


def kept_check(cert_path) -> dict:
    """`check_certificate(cert_path)`, kept at CERT.check.json and read back while every file
    it reads (the certificate, its leaves, its model) and the library's code are the same, by
    their sha256 (`fileio.cached_json`): the book's chapters and their tests read the answer
    of one check."""
    from .fileio import cached_json, code_version

    path = Path(cert_path)
    files = {str(path): sha256(path)}
    try:  # reading it checks the model's and the leaves' sha256 against those it records: key on them
        c = read_certificate(path)
        files |= {str(f): c.data.get(k) or sha256(f) for f, k in ((c.model, "model_sha256"), (c.leaves, "leaves_sha256"))
                  if f is not None and f.is_file()}
    except CertificateError:  # refused: the answer says why, keyed by the certificate alone
        pass
    key = {"files": files, "code": code_version()}
    return cached_json(path.with_name(path.stem + ".check.json"), key, lambda: check_certificate(path))


def check_certificate(cert_path, depth: int = 16, budget: int = 2048, given=None, model=None,
                      progress: bool = False, cluster=None) -> dict:
    """Re-validate CERT.json: its statement (rebuilt from its data, its digest checked), the
    hashes of its model and leaf files, the partition of X by the leaves of each condition,
    each leaf, and each grown cell (`check_cells`). Returns {"valid": bool, "statement": its
    lines, "statement_sha256": ..., "conditions": {...}, "cells": {...}, "times": where the
    seconds went: reading, each condition, the cells, in all}; a certificate that
    cannot be read as one is INVALID, with the reason. `depth` and `budget`: bisections and
    sub-boxes allowed per leaf or cell. `given` (a `statement.Statement`) and `model`: what a
    reviewer ties the certificate to, or passes from outside its folder
    (`certfile.read_certificate`). A file that is not a certificate at all is an error
    (`certfile.NotACertificate`), not a verdict. `progress`: a bar per condition and one for
    the cells (tqdm, on stderr). `cluster` (`safedoa.cluster.Cluster`): the leaves and cells
    are re-proved in parts on its workers, the same proofs and the same verdict."""
    cert_path = Path(cert_path)
    start = time.perf_counter()
    out = {"certificate": str(cert_path), "conditions": {}, "valid": False, "times": {}}
    try:
        c = read_certificate(cert_path, given, model)
    except NotACertificate:
        raise
    except CertificateError as exc:
        return out | {"reason": str(exc)}
    out |= {"statement": c.statement.lines(76), "statement_sha256": c.statement.digest}  # printed indented by 4
    out["times"]["read_s"] = time.perf_counter() - start
    try:  # an enclosure that overflows is inf (NaN: unproved, `I`), which proves nothing: no warning
        with np.errstate(over="ignore", invalid="ignore"):
            return _check(c, out, depth, budget, progress, cluster)
    except KeyError as exc:
        return out | {"reason": f"certificate {cert_path} lacks {exc}: not a safedoa certificate"}
    finally:
        out["times"]["total_s"] = time.perf_counter() - start


def _check(c, out: dict, depth: int, budget: int, progress: bool = False, cluster=None) -> dict:
    from .network import load_model

    cert, st = c.data, c.statement
    verified, growth = bool(cert.get("verified")), "growth" in cert
    ly = c.lyapunov
    if not (verified or growth or ly):
        out["reason"] = "the certificate does not claim verified levels"
        return out
    if c.leaves is None:
        out["reason"] = "the certificate names no leaves file"
        return out
    mlp = None if c.model is None else load_model(c.model, st.n)
    if verified and cert.get("form", "paper") == "paper" and not cert["w1"] < cert["w2"]:
        out["reason"] = "levels do not satisfy w1 < w2"
        return out
    if st.disturbances and verified and cert.get("form") != "shell":
        out["reason"] = "with disturbances the neural core is proved in the shell form (s) only"
        return out
    checker = Checker(st.states, st.f, st.g, np.array(cert["P"]), mlp.weights if mlp else [], mlp.biases if mlp else [],
                      lyapunov=st.lyapunov if ly else None, h=st.dt, theta=st.disturbances)
    if not _equilibrium(checker):
        out["reason"] = ("the origin is not an equilibrium of the statement's f"
                         + (" for every theta (f(0, theta) is not identically 0)" if st.disturbances else ""))
        return out
    root_lo, root_hi = st.lo, st.hi
    T_lo, T_hi = checker.Theta
    data = c.arrays()
    valid = True
    for k, (premise, conclusion) in conditions(cert, len(st.g), st.box).items():
        began = time.perf_counter()
        top = (np.concatenate([root_lo, T_lo]), np.concatenate([root_hi, T_hi]))  # X x Theta (X without theta)
        if k == "q" and "q_lo" not in data:  # a certificate written before (q) had leaves: searched from X
            lo, hi, d, b = top[0][None], top[1][None], SEARCH_DEPTH, SEARCH_BOXES
        else:
            lo, hi, d, b = data[f"{k}_lo"], data[f"{k}_hi"], depth, budget
        err = partition_error(lo, hi, *top)
        with _bar(len(lo), f"check ({k}): leaves re-proved", "leaf", progress) as bar:
            bad = None if err else check_leaves(checker, premise, conclusion, lo, hi, d, b, bar.update, cluster)
        if err is None and bad is None and k == "q":
            err = quadratic_core(checker, cert, st)
        ok = err is None and bad is None
        out["conditions"][k] = {"ok": ok, "leaves": int(len(lo))} | ({"searched": True} if d == SEARCH_DEPTH else {})
        out["times"][f"{k}_s"] = time.perf_counter() - began
        if err:
            out["conditions"][k]["reason"] = err
        if bad is not None:
            out["conditions"][k]["reason"] = f"leaf {bad} {lo[bad].tolist()} .. {hi[bad].tolist()} is not re-proved"
        valid &= ok
    if growth:
        began = time.perf_counter()
        with _bar(len(data["cells_index"]), "check: grown cells re-proved", "cell", progress) as bar:
            out["cells"] = check_cells(checker, cert, st.box, data["cells_index"], data["cells_round"],
                                       data["cells_steps"], has_W=verified, depth=depth, budget=budget,
                                       level=ly["level"] if ly else None,
                                       splits=data["cells_splits"] if "cells_splits" in data else None, tick=bar.update,
                                       cluster=cluster)
        out["times"]["cells_s"] = time.perf_counter() - began
        valid &= out["cells"]["ok"]
    out["valid"] = bool(valid)
    if valid:
        out["claim"] = claim(cert, verified, ly, out.get("cells", {}).get("cells", 0), list(out["conditions"]))
    return out


def _bar(total: int, desc: str, unit: str, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not progress, leave=False)


def _equilibrium(checker: Checker) -> bool:
    """Is the origin an equilibrium of f: f(0) enclosed around 0 by own interval bounds, or,
    with disturbances, f(0, theta) = 0 identically (sympy: c1's local argument needs it for
    every theta, which no sample shows)."""
    if checker.theta:
        return all(sp.simplify(fi.xreplace({x: 0 for x in checker.states})) == 0 for fi in checker.f)
    zero = np.zeros((1, len(checker.states)))
    return all(v.lo[0] <= 0 <= v.hi[0] for v in (checker.bounds(f"f{i}", zero, zero) for i in range(len(checker.f))))


SEARCH_DEPTH, SEARCH_BOXES = 80, 50_000_000  # (q) without leaves: bisections and sub-boxes from X (counts)
EPS_C1 = 5e-4  # the checker's margin in the closed form of c1: d = lambda_min(Q) - EPS_C1 (certify's: 1e-3)
INFLATE = 1e-6  # B = [-R, R] is checked inflated by this relative margin, so that {V_P <= c1} lies in it
PER_AXIS = {1: 256, 2: 48, 3: 14, 4: 7}  # sub-boxes of B per axis for its bounds (3 in more dimensions)


def quadratic_core(checker: Checker, cert: dict, st) -> str | None:
    """Why {V_P <= c2_quadratic} is not, beside (q), a safe ROA of the statement's system, or
    None. Section IX-A, derived again: P solves A^T P A - P = -Q with Q = I up to a residual
    rho (A = Df(0) from f), which lowers d = 1 - rho - EPS_C1; B = [-R, R] (R recorded,
    inflated by INFLATE) lies in S and eta_B bounds the Hessians of f on it (own interval
    bounds on a grid of sub-boxes); c1 <= min(a1, a2) of the closed form, so {V_P <= c1} lies
    in B and V_P decreases on it; and {V_P <= c2_quadratic} lies in X where c2_quadratic > c1."""
    P, n = np.array(cert["P"], float), st.n
    c1, c2 = cert["c1"], cert["c2_quadratic"]
    Pinv = _inverse_diagonal(P)  # exact, in rationals: None where P is not positive definite
    if Pinv is None:
        return "P is not symmetric positive definite"
    lam, U = np.linalg.eigh(P)
    # the leaves of (q) cover X: the shell c1 <= V_P <= c2 must lie in it (the extent of {V_P <= c}
    # along x_i is sqrt(c (P^-1)_ii), compared in exact arithmetic); {V_P <= c1} needs only B
    if c2 > c1 and not all(Fraction(c2) * q <= Fraction(min(-a, b)) ** 2 for q, a, b in zip(Pinv, st.lo, st.hi)):
        return f"{{V_P <= {c2:.6g}}} does not lie in X"
    root, iroot = U @ np.diag(np.sqrt(lam)) @ U.T, U @ np.diag(1 / np.sqrt(lam)) @ U.T
    T_lo, T_hi = checker.Theta
    if checker.theta:  # lambda_min(Q(theta)) and |P^1/2 A(theta) P^-1/2| bounded over Theta
        q_min, A_norm = _over_theta(checker, P, root, iroot, T_lo, T_hi)
    else:  # Q = I up to the residual rho of A^T P A - P = -Q
        zero = {s: I(np.zeros(1), np.zeros(1)) for s in st.states}
        A = np.array([[float(np.mean([v.lo, v.hi])) for v in (_eval(e, zero, (1,)) for e in row)] for row in checker.Df])
        q_min, A_norm = 1 - np.linalg.norm(A.T @ P @ A - P + np.eye(n), 2), np.linalg.norm(root @ A @ iroot, 2)
    R = np.array(cert["quadratic"]["B_radius"], float) * (1 + INFLATE)
    blo, bhi = _grid(-R, R, PER_AXIS.get(n, 3))
    if any(checker.bounds(f"g{j}", blo, bhi).hi.max() >= 1 for j in range(len(st.g))):
        return f"B = [-R, R], R = {R.tolist()}, is not inside S"
    blo, bhi = _grid(np.concatenate([-R, T_lo]), np.concatenate([R, T_hi]), PER_AXIS.get(n + len(T_lo), 3))
    env, M = checker._env(blo, bhi), np.zeros((n, n, n))  # M_i >= |Hessian of f_i| entrywise on B (x Theta)
    for i, a, b, H in checker.hessians():
        v = _eval(H, env, (len(blo),))
        M[i, a, b] = M[i, b, a] = np.max(np.maximum(np.abs(v.lo), np.abs(v.hi)))
    eta = np.array([np.linalg.norm(Mi, 2) for Mi in M]) * (1 + 1e-12)
    alpha = np.linalg.norm(P, 2) * float(eta @ eta) / (4 * lam[0])
    beta = np.linalg.norm(np.abs(root) @ eta) * A_norm
    d = q_min - EPS_C1
    a1 = math.inf if alpha == 0 else ((-beta + math.sqrt(beta**2 + 4 * alpha * d)) / (2 * alpha)) ** 2
    inside = all(Fraction(c1) * q <= Fraction(r) ** 2 for q, r in zip(Pinv, R))  # {V_P <= c1} in B, exactly
    if not (c1 <= a1 and inside):
        return f"c1 = {c1:.6g} is above the closed form of Section IX-A (a1 = {a1:.6g}, or {{V_P <= c1}} not in B)"
    return None


def _grid(lo, hi, k: int):
    """The k^d boxes of a grid over [lo, hi] (d = len(lo)), as (lo, hi) arrays."""
    edges = [np.linspace(a, b, k + 1) for a, b in zip(lo, hi)]
    return tuple(np.stack([m.ravel() for m in np.meshgrid(*[e[s] for e in edges], indexing="ij")], 1)
                 for s in (slice(None, -1), slice(1, None)))


THETA_PER_AXIS = {1: 32, 2: 16, 3: 6}  # boxes of Theta per axis for the bounds over it (3 beyond)


def _over_theta(checker: Checker, P, root, iroot, T_lo, T_hi) -> tuple[float, float]:
    """(q, a) with q <= lambda_min(P - A(theta)^T P A(theta)) and a >= |P^1/2 A(theta) P^-1/2|_2
    for every theta in Theta, A(theta) = D_x f(0, theta): on each box of a grid of Theta, A's
    entries are enclosed by own interval arithmetic, M = P - A^T P A by interval products,
    and by Weyl's inequality lambda_min(M) >= lambda_min(M_c) - |M - M_c|_F, M_c its centre
    (float eigenvalues, less a margin of their rounding); a = |P^1/2 A_c P^-1/2| +
    | |P^1/2| A_r |P^-1/2| |_F, A in A_c +- A_r. A recorded q_min is not trusted: c1's closed
    form is derived again from these."""
    n = len(P)
    lo, hi = _grid(T_lo, T_hi, THETA_PER_AXIS.get(len(T_lo), 3))
    env = {t: I(lo[:, k], hi[:, k]) for k, (t, _, _) in enumerate(checker.theta)}
    at0 = {x: 0 for x in checker.states}
    A = [[_eval(e.xreplace(at0), env, (len(lo),)) for e in row] for row in checker.Df]
    Pk = [[I(np.full(len(lo), v), np.full(len(lo), v)) for v in row] for row in P.tolist()]  # floats: exact
    PA = [[_dot([Pk[i][k] for k in range(n)], [A[k][j] for k in range(n)]) for j in range(n)] for i in range(n)]
    M = [[Pk[i][j] - _dot([A[k][i] for k in range(n)], [PA[k][j] for k in range(n)]) for j in range(n)]
         for i in range(n)]
    Mlo, Mhi = (np.stack([np.stack([getattr(v, e) for v in row], 1) for row in M], 1) for e in ("lo", "hi"))
    Mc, Mr = (Mlo + Mhi) / 2, (Mhi - Mlo) / 2
    Mc, Mr = (Mc + np.swapaxes(Mc, 1, 2)) / 2, np.maximum(Mr, np.swapaxes(Mr, 1, 2))
    scale = np.linalg.norm(Mc, axis=(1, 2))
    q = np.linalg.eigvalsh(Mc)[:, 0] - np.linalg.norm(Mr, axis=(1, 2)) * (1 + 1e-12) - 1e-12 * n * scale
    Alo, Ahi = (np.stack([np.stack([getattr(v, e) for v in row], 1) for row in A], 1) for e in ("lo", "hi"))
    Ac, Ar = (Alo + Ahi) / 2, _up((Ahi - Alo) / 2)
    a = np.linalg.norm(root @ Ac @ iroot, 2, axis=(1, 2)) + np.linalg.norm(np.abs(root) @ Ar @ np.abs(iroot), axis=(1, 2))
    return float(q.min()), float(a.max() * (1 + 1e-12))


def _inverse_diagonal(P: np.ndarray):
    """The diagonal of P^-1 in exact rationals (P's floats are rationals), or None where P
    is not symmetric positive definite (a pivot of its Cholesky-like elimination <= 0)."""
    n = len(P)
    if P.shape != (n, n) or not np.all(np.isfinite(P)):
        return None
    M = [[Fraction(float(v)) for v in row] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(P)]
    if any(M[i][j] != M[j][i] for i in range(n) for j in range(i)):
        return None
    for k in range(n):  # Gauss-Jordan without pivoting: the pivots of an SPD matrix are positive
        if M[k][k] <= 0:
            return None
        for i in range(n):
            if i != k and M[i][k] != 0:
                m = M[i][k] / M[k][k]
                M[i] = [a - m * b for a, b in zip(M[i], M[k])]
    return [M[i][n + i] / M[i][i] for i in range(n)]


def claim(cert: dict, verified: bool, ly, cells: int, proved: list) -> str:
    """What a valid certificate proves, in one sentence: its region R is a safe ROA."""
    parts = [f"{{V_P <= {cert['c2_quadratic']:.6g}}}"]
    if verified:
        parts.append(f"{{x in X : W_N(x) <= {cert['w2']:.6g}}}")
    if ly:
        parts.append(f"{{x in X : L(x) <= {ly['level']:.6g}}}")
    if cells:
        parts.append(f"{cells} grown cells")
    theta = cert["statement"].get("disturbances") if isinstance(cert.get("statement"), dict) else None
    every = ("for every sequence theta_k in Theta, " if theta else "")
    return (f"R = {' u '.join(parts)} is a {'robust ' if theta else ''}safe ROA: {every}every trajectory from R "
            "stays in S and converges to 0 "
            f"(re-proved here: {', '.join(f'({k})' for k in proved)}"
            f"{' and the cells' if cells else ''})")
