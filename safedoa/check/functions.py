"""The bounded functions of the conditions: V_P, g_j, f_i, L and its step difference, W_N
and W_N(f(x)) - W_N(x), each enclosed on a batch of boxes by its natural interval extension
intersected with a mean-value form (interval gradients by the chain rule). The engine's twins
are `safedoa.enclosures.bounds` and `safedoa.enclosures.netbounds` (CROWN on the network).
"""
from __future__ import annotations

import numpy as np
import sympy as sp

from .intervals import I, dn, evaluate, meet, up


def _affine(x: I, W, b=None):
    """W x + b for intervals x (batch, k): centre-radius with an explicit rounding bound."""
    c, r = (x.lo + x.hi) / 2, up(np.maximum(x.hi - (x.lo + x.hi) / 2, (x.lo + x.hi) / 2 - x.lo))
    Wa = np.abs(W)
    yc, yr = c @ W.T, r @ Wa.T
    mag = np.abs(c) @ Wa.T + yr
    if b is not None:
        yc, mag = yc + b, mag + np.abs(b)
    err = up(yr + (W.shape[1] + 4) * 2.0**-52 * mag)
    return I(dn(yc - err), up(yc + err))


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
        slopes.append(I(np.maximum(dn(1 - up(np.tanh(far), 5) ** 2, 5), 0), np.minimum(up(1 - dn(np.tanh(near), 5) ** 2, 5), 1)))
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

    def env(self, lo, hi):
        return {s: I(lo[:, i], hi[:, i]) for i, s in enumerate(self.axes[:lo.shape[1]])}

    def _mv(self, nat: I, centre: I, grad: list, lo, hi):
        c = (lo + hi) / 2
        r = up(np.maximum(hi - c, c - lo))
        spread = np.zeros(lo.shape[0])
        for i, gi in enumerate(grad):
            spread = up(spread + up(np.maximum(np.abs(gi.lo), np.abs(gi.hi)) * r[:, i]))
        return I(np.maximum(nat.lo, dn(centre.lo - spread)), np.minimum(nat.hi, up(centre.hi + spread)))

    def bounds(self, name, lo, hi) -> I:
        shape = (lo.shape[0],)
        c = (lo + hi) / 2
        env, cenv = self.env(lo, hi), self.env(c, c)
        if name == "dL":
            h = I(np.full(shape, dn(self.step["h"])), np.full(shape, up(self.step["h"])))
            out = h * self.bounds("G", lo, hi)
            if self.step["H"]:  # Y: the hull of the x part of the box and [f] (over Theta too)
                n = len(self.states)
                fx = [evaluate(fi, env, shape) for fi in self.f]
                ylo = np.minimum(lo[:, :n], np.stack([v.lo for v in fx], 1))
                yhi = np.maximum(hi[:, :n], np.stack([v.hi for v in fx], 1))
                Fv = [evaluate(e, env, shape) for e in self.step["F"]]
                yenv = self.env(ylo, yhi)
                q = I(np.zeros(shape), np.zeros(shape))
                for k, l, e in self.step["H"]:
                    t = evaluate(e, yenv, shape) * (Fv[k].power(2) if k == l else Fv[k] * Fv[l])
                    q = q + (I(t.lo / 2, t.hi / 2) if k == l else t)
                out = out + h * h * q
            return meet(out, evaluate(self.sym["Ldiff"], env, shape))
        if name in self.sym:
            nat = evaluate(self.sym[name], env, shape)
            key = (name, lo.shape[1])  # on boxes of X, or of X x Theta
            if key not in self.grad:
                self.grad[key] = [sp.diff(self.sym[name], s) for s in self.axes[:lo.shape[1]]]
            grad = [evaluate(d, env, shape) for d in self.grad[key]]
            return self._mv(nat, evaluate(self.sym[name], cenv, shape), grad, lo, hi)
        n, m = len(self.states), lo.shape[1]  # W_N reads the x columns of a box of X (x Theta)
        Wx, gx = net_bounds(self.W, self.b, I(lo[:, :n], hi[:, :n]))
        Wc, _ = net_bounds(self.W, self.b, I(c[:, :n], c[:, :n]))
        zero = I(np.zeros(shape), np.zeros(shape))
        gW = [I(gx.lo[:, i], gx.hi[:, i]) for i in range(n)] + [zero] * (m - n)  # W_N(x) is free of theta
        if name == "W":
            return self._mv(Wx, Wc, gW, lo, hi)
        # dW = W(f(x)) - W(x): gradient (grad W)(f(x)) Df(x) - (grad W)(x), over x and theta
        fx = [evaluate(fi, env, shape) for fi in self.f]
        fc = [evaluate(fi, cenv, shape) for fi in self.f]
        Wf, gf = net_bounds(self.W, self.b, I(np.stack([v.lo for v in fx], 1), np.stack([v.hi for v in fx], 1)))
        Wfc, _ = net_bounds(self.W, self.b, I(np.stack([v.lo for v in fc], 1), np.stack([v.hi for v in fc], 1)))
        grad = []
        for i in range(m):
            gi = -gW[i]
            for j in range(len(self.f)):
                gi = gi + I(gf.lo[:, j], gf.hi[:, j]) * evaluate(self.Df_axes[j][i], env, shape)
            grad.append(gi)
        return self._mv(Wf - Wx, Wfc - Wc, grad, lo, hi)


