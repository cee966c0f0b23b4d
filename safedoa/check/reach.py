"""Own enclosures of f^j over boxes, for the grown cells: per step the natural extension, a
mean-value form, and an affine (or second-order) enclosure with Lohner's QR frame
(`Taylor`). The engine's twin is `safedoa.enclosures.reach`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .affine import Lin, lin_eval
from .functions import Checker
from .intervals import (
    EPS,
    INF,
    TINY,
    I,
    apply_err,
    bounds_of,
    centre_radius,
    chain,
    dn,
    dot,
    evaluate,
    matmul_err,
    meet,
    take,
    ub,
    up,
)
from .taylor2 import Quad, cube_quadratic, quad_eval


@dataclass
class Taylor:
    """Own affine enclosures {c + A u + Q s : |u| <= 1, s in [slo, shi]} (first-order Taylor
    models with the remainder kept in an orthogonal frame, Lohner's QR method), or with H
    second-order ones {c + A u + (u^T H_i u)_i + Q s}: the same mathematics as the
    growth's, written again over `evaluate` and numpy."""

    c: np.ndarray
    A: np.ndarray
    Q: np.ndarray
    slo: np.ndarray
    shi: np.ndarray
    H: np.ndarray | None = None

    @classmethod
    def of_boxes(cls, lo, hi):
        N, n = lo.shape
        e = 2 * EPS * np.maximum(np.abs(lo), np.abs(hi)) + TINY
        h = (hi - lo) / 2
        return cls((lo + hi) / 2, h[:, :, None] * np.eye(n), np.tile(np.eye(n), (N, 1, 1)), -e, e.copy())

    def take(self, k):
        return Taylor(self.c[k], self.A[k], self.Q[k], self.slo[k], self.shi[k], None if self.H is None else self.H[k])

    def _with_quad(self, y, rad):
        """y and rad widened by the box of the quadratic parts (unchanged without H)."""
        if self.H is None:
            return y, rad
        N, n = self.c.shape
        q = cube_quadratic(self.H.reshape(N * n, n, n))
        qm, qr = centre_radius(q.lo.reshape(N, n), q.hi.reshape(N, n), n)
        y = y + qm
        return y, ub(rad + qr + EPS * np.abs(y), n)

    def _y(self):
        """Centre and radius of a box holding Q S (and the quadratic parts, with H)."""
        n = self.c.shape[1]
        sm, sr = centre_radius(self.slo, self.shi, n)
        ym, eym = apply_err(self.Q, sm)
        return self._with_quad(ym, ub(apply_err(np.abs(self.Q), sr)[0] + eym, n))

    def box(self):
        n = self.c.shape[1]
        sm, sr = centre_radius(self.slo, self.shi, n)
        y, ey = apply_err(self.Q, sm)
        y, rad = self._with_quad(y, ub(np.abs(self.A).sum(-1) + apply_err(np.abs(self.Q), sr)[0] + ey, n))
        lo, hi = chain([self.c, y, -rad], False), chain([self.c, y, rad], True)
        return np.where(np.isnan(lo), -INF, lo), np.where(np.isnan(hi), INF, hi)

    def vmax(self, P):
        """Above x^T P x on the enclosure (P positive semi-definite; its maximum is at a
        vertex of the u-cube, plus a point of the box enclosure of Q S and of the quadratic
        parts)."""
        N, n = self.c.shape
        v = np.array([[(k >> d & 1) * 2.0 - 1 for d in range(n)] for k in range(2 ** n)])
        yq, yr = self._y()
        q = (self.c + yq)[:, None, :] + np.einsum("bij,kj->bki", self.A, v)
        r = ub(yr[:, None] + ((n + 2) * EPS * np.abs(self.A).sum(-1))[:, None]
                + 2 * EPS * (np.abs(self.c) + np.abs(yq))[:, None] + 2 * EPS * np.abs(q), n)
        Pa = np.abs(P)
        Pq = q @ P.T
        out = (q * Pq).sum(-1) + (2 * n + 4) * EPS * ((np.abs(q) @ Pa.T) * np.abs(q)).sum(-1) \
            + 2 * ((np.abs(Pq) + (n + 2) * EPS * (np.abs(q) @ Pa.T)) * r).sum(-1) + ((r @ Pa.T) * r).sum(-1)
        out = ub(out, 4 * n).max(1)
        return np.where(np.isnan(out), INF, out)


class Reach:
    """Own enclosures of f^j over boxes: the natural extension of each step intersected with
    the mean-value form of that step about the centre of its box, with the mean-value
    form of f^j, f^j(c) + J_j (B - c), J_j the interval product of the Jacobian enclosures
    along the step enclosures, and with the hull of the affine enclosure (`Taylor`, of
    first or second `order`)."""

    def __init__(self, checker: Checker, affine: bool = True, order: int = 1, within=None):
        if order not in (1, 2):
            raise ValueError(f"check: the Taylor order of the affine form is 1 or 2, got {order}")
        self.c = checker
        self.affine = affine
        self.order = order
        self.within = within  # (lo, hi) of X: a box is safe only inside it as well (held controls)

    def safe(self, lo, hi):
        """Is every box inside S (all g_j < 1), and with `within` inside X?"""
        ok = np.ones(len(lo), bool) if self.within is None else \
            np.all((lo >= self.within[0]) & (hi <= self.within[1]), 1)
        for j in range(len(self.c.g)):
            ok &= self.c.bounds(f"g{j}", lo, hi).hi < 1
        return ok

    def _theta(self, N) -> dict:
        """The disturbances as interval batches: a fresh theta in Theta at every step."""
        return {t: I(np.full(N, float(lo)), np.full(N, float(hi))) for t, lo, hi in self.c.theta}

    def taylor_step(self, t: Taylor) -> Taylor:
        """f over the set t in own affine arithmetic (`Lin`): x = x0 + A u + (Q diag(r)) w,
        x0 = c + Q m, S = m + [-r, r]; the part in u is the new A, T w + e goes into the new
        frame (with disturbances, each theta = its centre + its radius times a new symbol, whose
        coefficients go there too)."""
        n, N, p = t.c.shape[1], len(t.c), len(self.c.theta)
        sm, sr = centre_radius(t.slo, t.shi, n)
        y, ey = apply_err(t.Q, sm)
        x0 = t.c + y
        Gq = t.Q * sr[:, None, :]
        e0 = ub(ey + EPS * np.abs(x0) + EPS * np.abs(Gq).sum(-1), n)
        G = np.concatenate([t.A, Gq, np.zeros((N, n, p))], 2)
        tc = np.array([(lo + hi) / 2 for _, lo, hi in self.c.theta])
        tr = ub(np.array([max(hi - c, c - lo) for (_, lo, hi), c in zip(self.c.theta, tc)]), 1)
        te = EPS * np.abs(tc) + TINY
        Gt = np.concatenate([np.zeros((N, p, 2 * n)), np.tile(np.diag(tr).reshape(1, p, p), (N, 1, 1))], 2)             if p else None
        syms = [*self.c.states, *(s for s, _, _ in self.c.theta)]
        if self.order == 2:
            H = t.H if t.H is not None else np.zeros((N, n, n, n))
            vals = [Quad(x0[:, i], G[:, i], H[:, i], I(-e0[:, i], e0[:, i])) for i in range(n)] \
                + [Quad(np.full(N, tc[k]), Gt[:, k], np.zeros((N, n, n)), I(np.full(N, -te[k]), np.full(N, te[k])))
                   for k in range(p)]
            F = [quad_eval(fi, dict(zip(syms, vals)), 2 * n + p, n) for fi in self.c.f]
        else:
            vals = [Lin(x0[:, i], G[:, i], I(-e0[:, i], e0[:, i])) for i in range(n)] \
                + [Lin(np.full(N, tc[k]), Gt[:, k], I(np.full(N, -te[k]), np.full(N, te[k]))) for k in range(p)]
            F = [lin_eval(fi, dict(zip(syms, vals)), 2 * n + p) for fi in self.c.f]
        c1 = np.stack([v.c for v in F], 1)
        Gf = np.stack([v.g for v in F], 1)
        A1, T = Gf[:, :, :n], Gf[:, :, n:]
        eplo, ephi = np.stack([v.r.lo for v in F], 1), np.stack([v.r.hi for v in F], 1)
        order = np.argsort(-np.linalg.norm(T, axis=1), axis=1, kind="stable")
        Wm = np.take_along_axis(T, order[:, None, :], 2)  # n x (n + p): its QR's Q is n x n
        Q1 = np.linalg.qr(np.nan_to_num(Wm))[0]
        Qi = np.swapaxes(Q1, 1, 2)
        Pm, eP = matmul_err(Qi, Q1)
        theta = ub(ub(np.abs(np.eye(n) - Pm) + eP, n).sum(-1).max(-1), n)
        K, eK = matmul_err(Qi, T)
        em, er = centre_radius(eplo, ephi, n)
        ze, eze = apply_err(Qi, em)
        zr = ub((np.abs(K) + eK).sum(-1) + apply_err(np.abs(Qi), er)[0] + eze, n)
        big = ub((np.abs(T).sum(-1) + np.abs(em) + er).max(-1), n)
        qn = ub(np.abs(Qi).sum(-1).max(-1), n)
        with np.errstate(invalid="ignore", over="ignore"):
            neu = np.where(theta < 0.5, ub(theta / (1 - theta), n) * qn * big * (1 + 8 * EPS), INF)
            zr = ub(zr + neu[:, None], n)
            slo, shi = chain([ze, -zr], False), chain([ze, zr], True)
        bad = ~(np.isfinite(slo) & np.isfinite(shi)).all(1)
        H1 = np.stack([v.H for v in F], 1) if self.order == 2 else None
        return Taylor(c1, A1, Q1, np.where(bad[:, None], -INF, slo), np.where(bad[:, None], INF, shi), H1)

    def run(self, lo, hi, steps, P=None):
        """(X_j as (lo, hi), whether B and X_1 .. X_(j-1) are inside S, and a bound of
        x^T P x on the affine enclosure of f^j(B), inf without P) for each box, j its
        entry of `steps` (an array, or one count for all): the boxes step together, and
        each leaves when it has made its steps."""
        n, N = lo.shape[1], len(lo)
        steps = np.broadcast_to(np.asarray(steps, np.int64), (N,))
        L, U, ok = lo.copy(), hi.copy(), self.safe(lo, hi)  # the boxes with 0 steps: B itself
        vmax = np.full(N, INF)
        c = (lo + hi) / 2
        r = [I(dn(lo[:, d] - c[:, d]), up(hi[:, d] - c[:, d])) for d in range(n)]
        J = [[I(np.full(N, float(i == k)), np.full(N, float(i == k))) for k in range(n)] for i in range(n)]
        C = [I(c[:, d].copy(), c[:, d].copy()) for d in range(n)]
        X = [I(lo[:, d].copy(), hi[:, d].copy()) for d in range(n)]
        act, safe = np.nonzero(steps > 0)[0], ok[steps > 0]  # the boxes still stepping
        r, J, C, X = take(r, act), [take(row, act) for row in J], take(C, act), take(X, act)
        tm = Taylor.of_boxes(lo[act], hi[act]) if self.affine else None
        for j in range(1, int(steps.max(initial=0)) + 1):
            shape = (len(act),)
            th = self._theta(len(act))
            env = {s: X[i] for i, s in enumerate(self.c.states)} | th
            F = [evaluate(fi, env, shape) for fi in self.c.f]
            D = [[evaluate(e, env, shape) for e in row] for row in self.c.Df]
            J = [[dot([D[i][k] for k in range(n)], [J[k][q] for k in range(n)]) for q in range(n)] for i in range(n)]
            C = [evaluate(fi, {s: C[i] for i, s in enumerate(self.c.states)} | th, shape) for fi in self.c.f]
            # one step's mean-value form about the centre m of X: f(m) + [Df](X) (X - m)
            m = [I((v.lo + v.hi) / 2, (v.lo + v.hi) / 2) for v in X]
            Fm = [evaluate(fi, {s: m[i] for i, s in enumerate(self.c.states)} | th, shape) for fi in self.c.f]
            dm = [I(dn(v.lo - w.lo), up(v.hi - w.lo)) for v, w in zip(X, m)]
            X = [meet(meet(F[i], C[i] + dot(J[i], r)), Fm[i] + dot(D[i], dm)) for i in range(n)]
            if tm is not None:
                tm = self.taylor_step(tm)
                tlo, thi = tm.box()
                X = [meet(X[i], I(tlo[:, i], thi[:, i])) for i in range(n)]
            Xlo, Xhi = bounds_of(X)
            last = steps[act] == j
            L[act[last]], U[act[last]], ok[act[last]] = Xlo[last], Xhi[last], safe[last]
            if tm is not None and P is not None and last.any():
                vmax[act[last]] = tm.take(last).vmax(P)
            go = np.nonzero(~last)[0]
            if len(go) == 0:
                break
            act, safe = act[go], safe[go] & self.safe(Xlo[go], Xhi[go])
            r, J, C, X = take(r, go), [take(row, go) for row in J], take(C, go), take(X, go)
            tm = tm.take(go) if tm is not None else None
        return (L, U), ok, vmax


