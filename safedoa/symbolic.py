"""Evaluate sympy expressions with any arithmetic.

A system is written once in sympy. Every later stage needs the same expression
evaluated with a different kind of number: torch tensors for simulation and
training, intervals for rigorous bounds, dReal terms for export. This module
walks the expression tree once per call and hands each node to an `ops`
object, so each kind of number only has to say how to add, multiply, raise to
a power and apply the elementary functions.

An `ops` object provides: ``const(value, like)``, ``add(a, b)``, ``mul(a, b)``,
``pow_int(a, k)`` (integer k, possibly negative), ``sqrt(a)`` and one method per
name in `FUNCTIONS`.
"""
from __future__ import annotations

import numpy as np
import sympy as sp
import torch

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
    """
    cache: dict = {}

    def ev(node):
        if node in cache:
            return cache[node]
        if node.is_Symbol:
            out = env[node]
        elif node.is_Number or node in (sp.pi, sp.E):
            out = ops.const(float(node), like)
        elif isinstance(node, sp.Add):
            args = [ev(a) for a in node.args]
            out = args[0]
            for a in args[1:]:
                out = ops.add(out, a)
        elif isinstance(node, sp.Mul):
            args = [ev(a) for a in node.args]
            out = args[0]
            for a in args[1:]:
                out = ops.mul(out, a)
        elif isinstance(node, sp.Pow):
            base, k = ev(node.base), node.exp
            if k.is_Integer:
                out = ops.pow_int(base, int(k))
            elif k == sp.Rational(1, 2):
                out = ops.sqrt(base)
            else:  # k == -1/2
                out = ops.pow_int(ops.sqrt(base), -1)
        else:
            out = getattr(ops, FUNCTIONS[node.func])(ev(node.args[0]))
        cache[node] = out
        return out

    if isinstance(expr, (list, tuple)):
        return [ev(e) for e in expr]
    return ev(expr)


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
    """Elementwise torch arithmetic on batches; constants take the batch's shape and dtype."""

    def const(self, value, like):
        return torch.full_like(like, value)

    def add(self, a, b):
        return a + b

    def mul(self, a, b):
        return a * b

    def pow_int(self, a, k):
        return a**k

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        return getattr(torch, name)


FLOAT = FloatOps()
TORCH = TorchOps()
