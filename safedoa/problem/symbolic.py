"""Evaluate sympy expressions with any arithmetic.

A system is written once in sympy. Every later stage needs the same expression
evaluated with a different kind of number: torch tensors for simulation and
training, intervals for rigorous bounds, dReal terms for export. This module
walks the expression tree once into a list of steps and runs them with an `ops`
object, so each kind of number only has to say how to add, multiply, raise to
a power and apply the elementary functions.

An `ops` object provides: ``const(value, like)``, ``add(a, b)``, ``mul(a, b)``,
``pow_int(a, k)`` (integer k, possibly negative), ``sqrt(a)`` and one method per
name in `FUNCTIONS`.
"""
from __future__ import annotations

import numpy as np
import sympy as sp

# sympy function class -> name of the ops method that evaluates it.
FUNCTIONS = {
    sp.sin: "sin",
    sp.cos: "cos",
    sp.tan: "tan",
    sp.exp: "exp",
    sp.log: "log",
    sp.tanh: "tanh",
    sp.atan: "atan",
    sp.Abs: "abs",
}


class UnsupportedExpression(ValueError):
    """The expression uses an operation that no backend can evaluate."""


def number(v: float) -> sp.Expr:
    """v as sympy writes a coefficient: an integer or a short binary fraction exactly (so that
    mu = 1 in mu * x is x itself, and 0.5 is 1/2), other values as floats."""
    r = sp.Rational(float(v))
    return r if r.q <= 2**20 else sp.Float(float(v))


def closed_loop(f, g, states, inputs, K) -> tuple[tuple, tuple]:
    """(f, g) of x+ = f(x, u) under the feedback u = K x (K: one row per input, (symbol, lo,
    hi) per input in `inputs`, lo < 0 < hi): f(x, K x), and g with the bound K x in U added
    as two obstacles per input, (K x)_i / hi_i < 1 and (K x)_i / lo_i < 1. The system and its
    statement (`safedoa.problem.statement`) build it here alike, so that the checker derives
    the same closed loop from the certificate's statement and K."""
    Kx = [sp.Add(*(number(k) * x for k, x in zip(row, states))) for row in K]
    sub = {u: kx for (u, _, _), kx in zip(inputs, Kx)}
    bounds = [e for kx, (_, lo, hi) in zip(Kx, inputs) for e in (kx / number(hi), kx / number(lo))]
    return tuple(e.subs(sub) for e in f), (*g, *bounds)


def check_supported(expr: sp.Expr, where: str) -> None:
    """Raise `UnsupportedExpression` naming `where` if `expr` uses an unknown operation."""
    for node in sp.preorder_traversal(expr):
        if node.is_Symbol or node.is_Number or node in (sp.pi, sp.E):
            continue
        if isinstance(node, (sp.Add, sp.Mul)):
            continue
        if isinstance(node, sp.Pow):
            k = node.exp
            if not (k.is_Integer or k == sp.Rational(1, 2) or k == -sp.Rational(1, 2)):
                raise UnsupportedExpression(
                    f"{where}: power {node} has exponent {k}; only integer powers and "
                    "square roots are supported"
                )
            continue
        if node.func in FUNCTIONS:
            continue
        raise UnsupportedExpression(
            f"{where}: operation {node.func.__name__} in {node} is not supported; "
            f"use + - * /, integer powers, sqrt and {', '.join(sorted(FUNCTIONS.values()))}"
        )


def evaluate(expr, env: dict, ops, like=None):
    """Evaluate `expr` with the symbols bound by `env`, using the arithmetic of `ops`.

    `expr` is one sympy expression or a list of them (evaluated together: sub-expressions
    shared between them, as between a function and its gradient, are evaluated once).
    `like` is a value used to shape constants (for tensors: a batch of the right size).
    The tree is walked once per expression (`program`); each call runs its steps, the same
    operations in the same order as a walk would make them.
    """
    many = isinstance(expr, (list, tuple))
    steps, outs = program(tuple(expr) if many else (expr,))
    vals = []
    for kind, a in steps:
        if kind == "sym":
            v = env[a]
        elif kind == "const":
            v = ops.const(a, like)
        elif kind in ("add", "mul"):
            op, v = getattr(ops, kind), vals[a[0]]
            for k in a[1:]:
                v = op(v, vals[k])
        elif kind == "pow":
            v = ops.pow_int(vals[a[0]], a[1])
        elif kind == "sqrt":
            v = ops.sqrt(vals[a[0]])
        elif kind == "rsqrt":  # k == -1/2
            v = ops.pow_int(ops.sqrt(vals[a[0]]), -1)
        else:
            v = getattr(ops, a[0])(vals[a[1]])
        vals.append(v)
    return [vals[k] for k in outs] if many else vals[outs[0]]


_PROGRAMS: dict = {}  # expressions -> their program: a pure function of them, computed once


def program(exprs: tuple) -> tuple:
    """The steps that evaluate `exprs` (post-order, shared sub-expressions once) and the
    index of each expression's value among them."""
    if exprs in _PROGRAMS:
        return _PROGRAMS[exprs]
    steps, index = [], {}

    def walk(node):
        if node in index:
            return index[node]
        if node.is_Symbol:
            step = ("sym", node)
        elif node.is_Number or node in (sp.pi, sp.E):
            step = ("const", float(node))
        elif isinstance(node, (sp.Add, sp.Mul)):
            step = ("add" if isinstance(node, sp.Add) else "mul", tuple(walk(a) for a in node.args))
        elif isinstance(node, sp.Pow):
            base, k = walk(node.base), node.exp
            step = ("pow", (base, int(k))) if k.is_Integer else ("sqrt" if k == sp.Rational(1, 2) else "rsqrt", (base,))
        else:
            name = FUNCTIONS[node.func]
            step = ("fn", (name, walk(node.args[0])))
        steps.append(step)
        index[node] = len(steps) - 1
        return index[node]

    outs = [walk(e) for e in exprs]
    _PROGRAMS[exprs] = out = (tuple(steps), outs)
    return out


class FloatOps:
    """float64 arithmetic on single points (the reference evaluation); NaN, not an
    exception, where a function is undefined (log of a negative number, say)."""

    def const(self, value, like=None):
        return np.float64(value)

    def add(self, a, b):
        return a + b

    def mul(self, a, b):
        return a * b

    def pow_int(self, a, k):
        with np.errstate(all="ignore"):
            return np.float64(a) ** k if k >= 0 else 1.0 / np.float64(a) ** -k

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        fn = getattr(np, {"atan": "arctan"}.get(name, name))

        def call(a):
            with np.errstate(all="ignore"):
                return fn(np.float64(a))

        return call


class TorchOps:
    """Elementwise torch arithmetic on batches; constants take the batch's shape and dtype
    (torch is imported where a batch is evaluated, so that reading expressions needs none)."""

    def const(self, value, like):
        import torch

        return torch.full_like(like, value)

    def add(self, a, b):
        return a + b

    def mul(self, a, b):
        return a * b

    def pow_int(self, a, k):
        return a**k

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        import torch

        return getattr(torch, name)


FLOAT = FloatOps()
TORCH = TorchOps()
