"""Outward-rounded enclosures of f^j over batches of boxes, j = 1, 2, ... (the growth's
engine; the book's chapter 18, "Long horizons").

Three enclosures of X_j ⊇ f^j(B) are kept, each sound, and intersected at every step:

- the step-wise natural extension [f](X_(j-1)), intersected with the mean-value form of one
  step, f(m) + [Df](X_(j-1)) (X_(j-1) - m), m the centre of X_(j-1);
- the mean-value form of f^j on B: f^j(c) + J_j (B - c), J_j = [Df](X_(j-1)) ... [Df](X_0),
  whose width grows with the product of the Jacobians, not with the wrapping of boxes;
- the affine form (a first-order Taylor model with a remainder in a moving frame, Lohner's
  QR method):

      f^j(B) ⊂ { c_j + A_j u + Q_j s : u in [-1, 1]^n, s in S_j },

  S_j a box. One step: with S = m + [-r, r], the set is x = x0 + A u + (Q diag(r)) w,
  x0 = c + Q m, u and w in [-1, 1]^n. f is evaluated on it in affine arithmetic
  (`safedoa.enclosures.affine`: a first-order Taylor model through f's expression, each elementary
  function expanded on its own argument's range, with the Lagrange remainder there), which
  gives

      f(x) in c' + A' u + T w + e,   e a box (every remainder and rounding error),

  A' and T the parts linear in u and in w. T w + e is rewritten in a new orthogonal frame
  Q' (QR of T, whose columns are already scaled by r, ordered by length):
  S' = [Q'^-1](T w + e), with Q'^-1 enclosed rigorously as
  Q'^T + E, |E| bounded through theta = ||I - Q'^T Q'||_inf < 1 (Neumann series:
  ||Q'^-1 - Q'^T||_inf <= theta / (1 - theta) ||Q'^T||_inf). Keeping the remainder in the
  frame Q' is what stops it wrapping: the plain update r <- |M| r + |e| grows like
  rho(|M|)^j, which exceeds 1 for a weakly damped rotation even where rho(M) < 1. Taking
  the remainder per operation, not as 1/2 d^T [D^2 f_i](H) d over the box hull H, is what
  lets 21 times as many of power_4d's cells join (20^4 cells, the quadratic core alone:
  42234, against 1982): its coupling sin(x1 - x3) is expanded on the range of x1 - x3,
  where the generators of x1 and x3 cancel, and a product's cross terms keep their signs.

Floating-point products of matrices are bounded by |fl(A B) - A B| <= gamma |A| |B| with
gamma = (k + 2) 2^-52 for inner dimension k (more than twice the classical k 2^-53 / (1 - k
2^-53), which also covers the rounding of |A| |B| itself); sums of non-negative radii are
rounded up by a relative (2n + 8) 2^-52 and an absolute 1e-300.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp
import torch

from ..base.rounding import U, sum_bound, ulp
from ..problem.symbolic import evaluate
from ..problem.systems import System
from .affine import AFFINE, Lin
from .bounds import INTERVAL, Interval, SymbolicFunction, interval_extension
from .taylor2 import SECOND_ORDER, Quad, quad_range


def _meet(a: Interval, b: Interval) -> Interval:
    return Interval(torch.maximum(a.lo, b.lo), torch.minimum(a.hi, b.hi))


def _stack(ivs):
    return torch.stack([v.lo for v in ivs], 1), torch.stack([v.hi for v in ivs], 1)


def _matvec(J, r):
    """Interval matrix (list of rows of Intervals) times interval vector."""
    out = []
    for row in J:
        acc = INTERVAL.mul(row[0], r[0])
        for a, b in zip(row[1:], r[1:]):
            acc = INTERVAL.add(acc, INTERVAL.mul(a, b))
        out.append(acc)
    return out


def _matmul(D, J):
    n = len(J)
    return [[_matvec([D[i]], [J[k][c] for k in range(n)])[0] for c in range(n)] for i in range(n)]


# ---- rigorous floating-point linear algebra, batched ------------------------------------------

def _mm(A, B):
    """(fl(A B), a bound of |fl(A B) - A B|) for batches of matrices."""
    k = A.shape[-1]
    return A @ B, sum_bound((k + 2) * U * (A.abs() @ B.abs()), k)


def _mv(A, x):
    """(fl(A x), a bound of its error) for batches of matrices A (N, n, k) and vectors x (N, k)."""
    y, e = _mm(A, x.unsqueeze(-1))
    return y[..., 0], e[..., 0]


def _sum(terms, up: bool):
    """A sum of floats rounded down (or up) by one ulp after every addition."""
    acc = terms[0]
    for t in terms[1:]:
        lo, hi = ulp(acc + t, acc + t)
        acc = hi if up else lo
    return acc


def _mid_rad(lo, hi, n: int):
    """Centre m and radius r with [lo, hi] ⊂ [m - r, m + r]."""
    m = (lo + hi) / 2
    return m, sum_bound(torch.maximum(hi - m, m - lo), n)


def _quad_box(H):
    """(lo, hi) (N, n) enclosing u^T H_i u over the cube, component by component."""
    N, n = H.shape[:2]
    q = quad_range(H.reshape(N * n, n, n))
    return q.lo.reshape(N, n), q.hi.reshape(N, n)


@dataclass
class Affine:
    """A batch of affine enclosures {c + A u + Q s : u in [-1, 1]^n, s in [slo, shi]}, or,
    with H, second-order ones {c + A u + (u^T H_i u)_i + Q s}."""

    c: torch.Tensor    # (N, n)
    A: torch.Tensor    # (N, n, n)
    Q: torch.Tensor    # (N, n, n)
    slo: torch.Tensor  # (N, n)
    shi: torch.Tensor  # (N, n)
    H: torch.Tensor | None = None  # (N, n, n, n): H[:, i] the quadratic form of component i

    @classmethod
    def box(cls, lo, hi) -> "Affine":
        """The boxes [lo, hi] themselves: c their centre, A the half-widths, Q = I, and S the
        rounding of c and A (so that c + A u + S covers [lo, hi] exactly)."""
        N, n = lo.shape
        c, h = (lo + hi) / 2, (hi - lo) / 2
        # c and h are each within half an ulp of the exact centre and half-width, so
        # c - h and c + h are within |x| 2^-52 of lo and hi
        e = 2 * U * torch.maximum(lo.abs(), hi.abs()) + 1e-300
        slo, shi = -e, e
        eye = torch.eye(n, dtype=lo.dtype).expand(N, n, n).clone()
        return cls(c, torch.diag_embed(h), eye, slo, shi)

    def take(self, k) -> "Affine":
        return Affine(self.c[k], self.A[k], self.Q[k], self.slo[k], self.shi[k],
                      None if self.H is None else self.H[k])

    def _y(self):
        """Centre and radius of a box enclosing Q S (plus the quadratic part's box, with H)."""
        n = self.c.shape[1]
        sm, sr = _mid_rad(self.slo, self.shi, n)
        ym, eym = _mv(self.Q, sm)
        yr = sum_bound(_mv(self.Q.abs(), sr)[0] + eym, n)
        if self.H is not None:
            qm, qr = _mid_rad(*_quad_box(self.H), n)
            ym = ym + qm
            yr = sum_bound(yr + qr + U * ym.abs(), n)
        return ym, yr

    def quadratic_max(self, P: torch.Tensor) -> torch.Tensor:
        """An upper bound of x^T P x over each enclosure, P positive semi-definite. A convex
        function takes its maximum over c + A [-1, 1]^n + Y at c + A v + y for a vertex v of
        the cube (2^n of them) and some y in Y, here the box enclosure of Q S (and of the
        quadratic parts, with H); about q, the float c + A v + mid(Y), with |e| <= r covering
        the rest, (q + e)^T P (q + e) <= q^T P q + 2 |P q| . r + r^T |P| r."""
        N, n = self.c.shape
        v = torch.tensor([[(k >> d & 1) * 2.0 - 1 for d in range(n)] for k in range(2 ** n)], dtype=self.c.dtype)
        ym, yr = self._y()
        Av = torch.einsum("bij,kj->bki", self.A, v)  # (N, 2^n, n), exact up to rounding:
        eAv = sum_bound((n + 2) * U * self.A.abs().sum(-1), n)  # |A| |v| with |v| = 1
        q = (self.c + ym).unsqueeze(1) + Av
        r = sum_bound(yr.unsqueeze(1) + eAv.unsqueeze(1) + 2 * U * (self.c.abs() + ym.abs()).unsqueeze(1)
                + 2 * U * q.abs(), n)
        Pq = q @ P.T
        qPq = (q * Pq).sum(-1)
        Pa = P.abs()
        mag = (q.abs() @ Pa.T * q.abs()).sum(-1)
        bound = qPq + (2 * n + 4) * U * mag + 2 * ((Pq.abs() + (n + 2) * U * (q.abs() @ Pa.T)) * r).sum(-1) \
            + ((r @ Pa.T) * r).sum(-1)
        out = sum_bound(bound, 4 * n).amax(1)
        return torch.where(torch.isnan(out), torch.inf, out)

    def hull(self):
        """(lo, hi) of the box hull, outward rounded; non-finite parts become -inf / inf."""
        n = self.c.shape[1]
        sm, sr = _mid_rad(self.slo, self.shi, n)
        y, ey = _mv(self.Q, sm)
        rad = sum_bound(self.A.abs().sum(-1) + _mv(self.Q.abs(), sr)[0] + ey, n)
        if self.H is not None:
            qm, qr = _mid_rad(*_quad_box(self.H), n)
            y = y + qm
            rad = sum_bound(rad + qr + U * y.abs(), n)
        lo, hi = _sum([self.c, y, -rad], False), _sum([self.c, y, rad], True)
        lo = torch.where(torch.isnan(lo), -torch.inf, lo)
        hi = torch.where(torch.isnan(hi), torch.inf, hi)
        return lo, hi


class Reach:
    """Outward-rounded enclosures of f^j over batches of boxes (see the module docstring),
    and safety of the enclosures. `affine=False` keeps the two box forms alone; `order=2`
    makes the affine form a second-order one (`safedoa.enclosures.taylor2`: the terms quadratic in u
    are carried from step to step, only the cubic ones go to the remainder). `within`: a
    box is safe only inside X as well (the held controls of a controlled growth: its closed
    loop stays in S and in X)."""

    def __init__(self, system: System, affine: bool = True, order: int = 1, within: bool = False):
        if order not in (1, 2):
            raise ValueError(f"the Taylor order of the affine form is 1 or 2, got {order}")
        self.system = system
        self.n = system.n
        self.p = len(system.theta)  # disturbances: a fresh theta in Theta at every step
        self.symbols = system.axes
        Dx = sp.Matrix(system.f).jacobian(system.states) if self.p else system.jacobian
        self.jac = [e for row in Dx.tolist() for e in row]
        self.g = [SymbolicFunction(gj, system.states, f"g{j}") for j, gj in enumerate(system.g)]
        self.affine = affine
        self.order = order
        self.within = within
        lo_T, hi_T = system.Theta if self.p else (np.zeros(0), np.zeros(0))
        self.theta_lo, self.theta_hi = torch.from_numpy(lo_T), torch.from_numpy(hi_T)

    def _boxes(self, lo, hi):
        """The boxes [lo, hi] of X, times Theta with disturbances."""
        if not self.p:
            return lo, hi
        N = lo.shape[0]
        return (torch.cat([lo, self.theta_lo.to(lo).expand(N, -1)], 1),
                torch.cat([hi, self.theta_hi.to(hi).expand(N, -1)], 1))

    def f_and_Df(self, lo, hi):
        """[f](X, Theta) and [D_x f](X, Theta) (Theta: without disturbances, nothing)."""
        vals = interval_extension([*self.system.f, *self.jac], self.symbols, *self._boxes(lo, hi))
        F, D = vals[: self.n], vals[self.n:]
        return F, [D[i * self.n:(i + 1) * self.n] for i in range(self.n)]

    def f(self, lo, hi):
        return interval_extension(list(self.system.f), self.symbols, *self._boxes(lo, hi))

    def safe(self, lo, hi) -> torch.Tensor:
        """Is every box inside S (all g_j < 1), and with `within` inside X? (NaN: no.)"""
        ok = torch.ones(lo.shape[0], dtype=torch.bool)
        if self.within:
            ok &= ((lo >= torch.from_numpy(self.system.lo)) & (hi <= torch.from_numpy(self.system.hi))).all(1)
        for g in self.g:
            ok &= g.bounds(lo, hi)[1] < 1
        return ok

    def affine_step(self, a: Affine) -> Affine:
        """The affine enclosure of f over the set that `a` encloses (see the module
        docstring): f evaluated in affine arithmetic (`safedoa.enclosures.affine`) on
        x = x0 + A u + (Q diag(r)) w, x0 = c + Q m, S = m + [-r, r], the noise symbols (u, w);
        its part in u is the new A, its part in w with the remainders, T w + e, is put into the
        new frame."""
        n, N = self.n, a.c.shape[0]
        sm, sr = _mid_rad(a.slo, a.shi, n)
        y, ey = _mv(a.Q, sm)
        x0 = a.c + y
        Gq = a.Q * sr.unsqueeze(1)  # column k of Q times r_k
        e0 = sum_bound(ey + U * x0.abs() + U * Gq.abs().sum(-1), n)
        G = torch.cat([a.A, Gq], 2)
        p = self.p
        if p:  # theta = its centre + its radius times a fresh symbol of its own, one per disturbance
            tc = (self.theta_lo + self.theta_hi).to(x0) / 2
            tr = sum_bound(torch.maximum(self.theta_hi.to(x0) - tc, tc - self.theta_lo.to(x0)), 1)
            te = U * tc.abs() + 1e-300  # the rounding of the centre
            G = torch.cat([G, x0.new_zeros(N, n, p)], 2)
            Gt = torch.cat([x0.new_zeros(N, p, 2 * n), torch.diag_embed(tr.expand(N, p))], 2)
        if self.order == 2:
            H = a.H if a.H is not None else x0.new_zeros(N, n, n, n)
            xs = [Quad(x0[:, i], G[:, i], H[:, i], -e0[:, i], e0[:, i]) for i in range(n)]
            ts = [Quad(tc[k].expand(N), Gt[:, k], x0.new_zeros(N, n, n), -te[k].expand(N), te[k].expand(N))
                  for k in range(p)] if p else []
            ops = SECOND_ORDER
        else:
            xs, ops = [Lin(x0[:, i], G[:, i], -e0[:, i], e0[:, i]) for i in range(n)], AFFINE
            ts = [Lin(tc[k].expand(N), Gt[:, k], -te[k].expand(N), te[k].expand(N)) for k in range(p)] if p else []
        F = evaluate(list(self.system.f), dict(zip(self.symbols, xs + ts)), ops, like=xs[0])
        H1 = torch.stack([v.H for v in F], 1) if self.order == 2 else None
        c1 = torch.stack([v.c for v in F], 1)
        Gf = torch.stack([v.g for v in F], 1)  # (N, n, 2n)
        A1, T = Gf[:, :, :n], Gf[:, :, n:]
        eplo, ephi = torch.stack([v.lo for v in F], 1), torch.stack([v.hi for v in F], 1)
        # the new frame: QR of T (its columns already scaled by the radii of S), columns by
        # decreasing length (sqrt of the sum of squares: the checker's np.linalg.norm, and a
        # tenth of vector_norm's time; ties in the checker's stable order)
        order = torch.argsort(-(T * T).sum(1).sqrt(), dim=1, stable=True)
        Wm = torch.gather(T, 2, order.unsqueeze(1).expand(N, n, T.shape[2]))
        Q1 = torch.linalg.qr(torch.nan_to_num(Wm))[0]
        Qi = Q1.transpose(1, 2)
        P, eP = _mm(Qi, Q1)
        E = sum_bound((torch.eye(n, dtype=x0.dtype) - P).abs() + eP, n)
        theta = sum_bound(E.sum(-1).amax(-1), n)
        # S' = Qi (T w + e) + (Q'^-1 - Qi) (T w + e), the first with the matrix K = Qi T, whose
        # near-triangular form is what keeps S' from wrapping
        K, eK = _mm(Qi, T)
        em, er = _mid_rad(eplo, ephi, n)
        ze, eze = _mv(Qi, em)
        zr = sum_bound((K.abs() + eK).sum(-1) + _mv(Qi.abs(), er)[0] + eze, n)
        # ||T w + e||_inf, for the Neumann term
        ybig = sum_bound((T.abs().sum(-1) + em.abs() + er).amax(-1), n)
        qnorm = sum_bound(Qi.abs().sum(-1).amax(-1), n)
        neumann = torch.where(theta < 0.5, sum_bound(theta / (1 - theta), n) * qnorm * ybig * (1 + 8 * U), torch.inf)
        zr = sum_bound(zr + neumann.unsqueeze(1), n)
        slo, shi = _sum([ze, -zr], False), _sum([ze, zr], True)
        bad = ~(torch.isfinite(slo) & torch.isfinite(shi)).all(1)
        slo, shi = torch.where(bad.unsqueeze(1), -torch.inf, slo), torch.where(bad.unsqueeze(1), torch.inf, shi)
        return Affine(c1, A1, Q1, slo, shi, H1)

    def run(self, lo, hi, steps: int, visit):
        """For j = 1..steps: visit(j, idx, L_j, U_j, safe_j, affine_j), with idx the indices (into the
        batch of boxes [lo, hi]) of the boxes still stepping, [f^j](B) ⊂ [L_j, U_j] and
        safe_j whether B, [f](B), ..., [f^(j-1)](B) are all inside S (affine_j: the affine
        enclosure of f^j(B), or None). `visit` returns a mask
        of the boxes that stop there; a box also stops once it leaves S or its enclosure is
        no longer finite (no later j could serve)."""
        n = self.n
        idx = torch.arange(lo.shape[0])
        c = (lo + hi) / 2
        r = [Interval(*ulp(lo[:, d] - c[:, d], hi[:, d] - c[:, d])) for d in range(n)]
        one = torch.ones_like(c[:, 0])
        J = [[Interval(one if i == k else 0 * one, one if i == k else 0 * one, value=float(i == k))
              for k in range(n)] for i in range(n)]
        Clo, Chi = c, c  # enclosure of f^j(c)
        Xlo, Xhi = lo, hi
        aff = Affine.box(lo, hi) if self.affine else None
        safe = self.safe(lo, hi)
        for j in range(1, steps + 1):
            F, D = self.f_and_Df(Xlo, Xhi)
            m = (Xlo + Xhi) / 2
            Fm = self.f(m, m)
            dm = [Interval(*ulp(Xlo[:, d] - m[:, d], Xhi[:, d] - m[:, d])) for d in range(n)]
            step_mv = [INTERVAL.add(Fm[i], v) for i, v in enumerate(_matvec(D, dm))]
            J = _matmul(D, J)
            C = self.f(Clo, Chi)
            comp_mv = [INTERVAL.add(C[i], v) for i, v in enumerate(_matvec(J, r))]
            X = [_meet(_meet(F[i], step_mv[i]), comp_mv[i]) for i in range(n)]
            nlo, nhi = _stack(X)
            if aff is not None:
                aff = self.affine_step(aff)
                alo, ahi = aff.hull()
                nlo, nhi = torch.maximum(nlo, alo), torch.minimum(nhi, ahi)
            Xlo, Xhi = nlo, nhi
            Clo, Chi = _stack(C)
            stop = visit(j, idx, Xlo, Xhi, safe, aff)
            if j == steps:
                break
            safe = safe & self.safe(Xlo, Xhi)
            go = (~stop & safe & torch.isfinite(Xlo).all(1) & torch.isfinite(Xhi).all(1)).nonzero()[:, 0]
            if go.numel() == 0:
                break
            if go.numel() < idx.numel():
                idx, safe, c = idx[go], safe[go], c[go]
                r = [Interval(v.lo[go], v.hi[go]) for v in r]
                J = [[Interval(v.lo[go], v.hi[go], v.value) for v in row] for row in J]
                Clo, Chi, Xlo, Xhi = Clo[go], Chi[go], Xlo[go], Xhi[go]
                aff = aff.take(go) if aff is not None else None


def widths(system: System, lo, hi, steps: int, affine: bool = True, order: int = 1) -> np.ndarray:
    """The median over the boxes [lo, hi] (torch, float64) of the widest side of their
    enclosure of f^j, for j = 1..steps (NaN once no box steps any more: left S or no
    longer finite): how fast enclosures wrap, with or without the affine form, of first or
    second order."""
    out = np.full(steps, np.nan)

    def visit(j, idx, L, U, safe, aff):
        out[j - 1] = float((U - L).amax(1).median())
        return torch.zeros(idx.numel(), dtype=torch.bool)

    Reach(system, affine=affine, order=order).run(lo, hi, steps, visit)
    return out
