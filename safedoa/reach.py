"""Outward-rounded enclosures of f^j over batches of boxes, j = 1, 2, ... (the growth's
engine; DESIGN.md "Long horizons: affine enclosures").

Three enclosures of X_j ⊇ f^j(B) are kept, each sound, and intersected at every step:

- the step-wise natural extension [f](X_(j-1)), intersected with the mean-value form of one
  step, f(m) + [Df](X_(j-1)) (X_(j-1) - m), m the centre of X_(j-1);
- the mean-value form of f^j on B: f^j(c) + J_j (B - c), J_j = [Df](X_(j-1)) ... [Df](X_0),
  whose width grows with the product of the Jacobians, not with the wrapping of boxes;
- the affine form (a first-order Taylor model with a remainder in a moving frame, Lohner's
  QR method):

      f^j(B) ⊂ { c_j + A_j u + Q_j s : u in [-1, 1]^n, s in S_j },

  S_j a box. One step, for x = c + A u + Q s in the set, d = x - c in the box H - c
  (H ⊇ X_j ∪ {c}, convex):

      f(x) = f(c) + Df(c) d + R(x),   R_i(x) = 1/2 d^T D^2 f_i(xi_i) d,  xi_i in H

  (Taylor with the Lagrange remainder, componentwise), so with M the midpoint of the
  enclosure [Df](c) and delta its radius,

      f(x) in c' + (M A) u + { (M Q) s + e },
      e = ([f](c) - c') + [-1, 1] (delta |d| + |fl(M A) - M A| 1) + 1/2 d^T [D^2 f_i](H) d.

  A' = fl(M A) is kept in floats (its rounding error goes into e). The set (M Q) S + e is
  rewritten in a new orthogonal frame Q' (QR of M Q with its columns scaled by the radii
  of S and ordered by length): S' = [Q'^-1]((M Q) S + e), with Q'^-1 enclosed rigorously as
  Q'^T + E, |E| bounded through theta = ||I - Q'^T Q'||_inf < 1 (Neumann series:
  ||Q'^-1 - Q'^T||_inf <= theta / (1 - theta) ||Q'^T||_inf). Keeping the remainder in the
  frame Q' is what stops it wrapping: the plain update r <- |M| r + |e| grows like
  rho(|M|)^j, which exceeds 1 for a weakly damped rotation even where rho(M) < 1.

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

from .bounds import INTERVAL, Interval, SymbolicFunction, _ulp, interval_extension
from .symbolic import UnsupportedExpression, check_supported
from .systems import System

_U = 2.0 ** -52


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

def _up(x, n: int):
    """An upper bound of a sum of at most 2n + 8 non-negative floats computed in floats."""
    return x * (1 + (2 * n + 8) * _U) + 1e-300


def _mm(A, B):
    """(fl(A B), a bound of |fl(A B) - A B|) for batches of matrices."""
    k = A.shape[-1]
    return A @ B, _up((k + 2) * _U * (A.abs() @ B.abs()), k)


def _mv(A, x):
    """(fl(A x), a bound of its error) for batches of matrices A (N, n, k) and vectors x (N, k)."""
    y, e = _mm(A, x.unsqueeze(-1))
    return y[..., 0], e[..., 0]


def _sum(terms, up: bool):
    """A sum of floats rounded down (or up) by one ulp after every addition."""
    acc = terms[0]
    for t in terms[1:]:
        lo, hi = _ulp(acc + t, acc + t)
        acc = hi if up else lo
    return acc


def _mid_rad(lo, hi, n: int):
    """Centre m and radius r with [lo, hi] ⊂ [m - r, m + r]."""
    m = (lo + hi) / 2
    return m, _up(torch.maximum(hi - m, m - lo), n)


@dataclass
class Affine:
    """A batch of affine enclosures {c + A u + Q s : u in [-1, 1]^n, s in [slo, shi]}."""

    c: torch.Tensor    # (N, n)
    A: torch.Tensor    # (N, n, n)
    Q: torch.Tensor    # (N, n, n)
    slo: torch.Tensor  # (N, n)
    shi: torch.Tensor  # (N, n)

    @classmethod
    def box(cls, lo, hi) -> "Affine":
        """The boxes [lo, hi] themselves: c their centre, A the half-widths, Q = I, and S the
        rounding of c and A (so that c + A u + S covers [lo, hi] exactly)."""
        N, n = lo.shape
        c, h = (lo + hi) / 2, (hi - lo) / 2
        # c and h are each within half an ulp of the exact centre and half-width, so
        # c - h and c + h are within |x| 2^-52 of lo and hi
        e = 2 * _U * torch.maximum(lo.abs(), hi.abs()) + 1e-300
        slo, shi = -e, e
        eye = torch.eye(n, dtype=lo.dtype).expand(N, n, n).clone()
        return cls(c, torch.diag_embed(h), eye, slo, shi)

    def take(self, k) -> "Affine":
        return Affine(self.c[k], self.A[k], self.Q[k], self.slo[k], self.shi[k])

    def quadratic_max(self, P: torch.Tensor) -> torch.Tensor:
        """An upper bound of x^T P x over each enclosure, P positive semi-definite. A convex
        function takes its maximum over c + A [-1, 1]^n + Y at c + A v + y for a vertex v of
        the cube (2^n of them) and some y in Y, here the box enclosure of Q S; about q, the
        float c + A v + mid(Y), with |e| <= r covering the rest,
        (q + e)^T P (q + e) <= q^T P q + 2 |P q| . r + r^T |P| r."""
        N, n = self.c.shape
        v = torch.tensor([[(k >> d & 1) * 2.0 - 1 for d in range(n)] for k in range(2 ** n)], dtype=self.c.dtype)
        sm, sr = _mid_rad(self.slo, self.shi, n)
        ym, eym = _mv(self.Q, sm)
        yr = _up(_mv(self.Q.abs(), sr)[0] + eym, n)
        Av = torch.einsum("bij,kj->bki", self.A, v)  # (N, 2^n, n), exact up to rounding:
        eAv = _up((n + 2) * _U * self.A.abs().sum(-1), n)  # |A| |v| with |v| = 1
        q = (self.c + ym).unsqueeze(1) + Av
        r = _up(yr.unsqueeze(1) + eAv.unsqueeze(1) + 2 * _U * (self.c.abs() + ym.abs()).unsqueeze(1)
                + 2 * _U * q.abs(), n)
        Pq = q @ P.T
        qPq = (q * Pq).sum(-1)
        Pa = P.abs()
        mag = (q.abs() @ Pa.T * q.abs()).sum(-1)
        bound = qPq + (2 * n + 4) * _U * mag + 2 * ((Pq.abs() + (n + 2) * _U * (q.abs() @ Pa.T)) * r).sum(-1) \
            + ((r @ Pa.T) * r).sum(-1)
        out = _up(bound, 4 * n).amax(1)
        return torch.where(torch.isnan(out), torch.inf, out)

    def hull(self):
        """(lo, hi) of the box hull, outward rounded; non-finite parts become -inf / inf."""
        n = self.c.shape[1]
        sm, sr = _mid_rad(self.slo, self.shi, n)
        y, ey = _mv(self.Q, sm)
        rad = _up(self.A.abs().sum(-1) + _mv(self.Q.abs(), sr)[0] + ey, n)
        lo, hi = _sum([self.c, y, -rad], False), _sum([self.c, y, rad], True)
        lo = torch.where(torch.isnan(lo), -torch.inf, lo)
        hi = torch.where(torch.isnan(hi), torch.inf, hi)
        return lo, hi


class Reach:
    """Outward-rounded enclosures of f^j over batches of boxes (see the module docstring),
    and safety of the enclosures. `affine=False` keeps the two box forms alone."""

    def __init__(self, system: System, affine: bool = True):
        self.system = system
        self.n = n = system.n
        self.jac = [e for row in system.jacobian.tolist() for e in row]
        self.g = [SymbolicFunction(gj, system.states, f"g{j}") for j, gj in enumerate(system.g)]
        # the Hessians' entries that are not identically 0, each once (k <= l), with the
        # weight of d_k d_l in 1/2 d^T H d
        self.hess = [(i, k, l, H[k, l]) for i, H in enumerate(system.hessians)
                     for k in range(n) for l in range(k, n) if H[k, l] != 0]
        try:
            for *_, e in self.hess:
                check_supported(e, "a second derivative of f")
        except (UnsupportedExpression, ValueError):
            affine = False  # no interval extension of a second derivative: the box forms only
        self.affine = affine

    def f_and_Df(self, lo, hi):
        vals = interval_extension([*self.system.f, *self.jac], self.system.states, lo, hi)
        F, D = vals[: self.n], vals[self.n:]
        return F, [D[i * self.n:(i + 1) * self.n] for i in range(self.n)]

    def f(self, lo, hi):
        return interval_extension(list(self.system.f), self.system.states, lo, hi)

    def safe(self, lo, hi) -> torch.Tensor:
        """Is every box inside S (all g_j < 1)? (NaN: no.)"""
        ok = torch.ones(lo.shape[0], dtype=torch.bool)
        for g in self.g:
            ok &= g.bounds(lo, hi)[1] < 1
        return ok

    def affine_step(self, a: Affine, Xlo, Xhi) -> Affine:
        """The affine enclosure of f over the set that `a` encloses, X ⊇ that set a box
        enclosure of it (see the module docstring)."""
        n, N = self.n, a.c.shape[0]
        c = a.c
        Hlo, Hhi = torch.minimum(Xlo, c), torch.maximum(Xhi, c)
        F, D = self.f_and_Df(c, c)
        Flo, Fhi = _stack(F)
        c1 = (Flo + Fhi) / 2
        elo, ehi = _ulp(Flo - c1, Fhi - c1)  # [f](c) - c'
        Dlo = torch.stack([torch.stack([v.lo for v in row], 1) for row in D], 1)
        Dhi = torch.stack([torch.stack([v.hi for v in row], 1) for row in D], 1)
        M, delta = _mid_rad(Dlo, Dhi, n)
        dlo, dhi = _ulp(Hlo - c, Hhi - c)
        dabs = torch.maximum(dlo.abs(), dhi.abs())
        # the Lagrange remainder 1/2 d^T [D^2 f_i](H) d
        R = [Interval(torch.zeros(N, dtype=c.dtype), torch.zeros(N, dtype=c.dtype)) for _ in range(n)]
        if self.hess:
            Hs = interval_extension([e for *_, e in self.hess], self.system.states, Hlo, Hhi)
            d = [Interval(dlo[:, k], dhi[:, k]) for k in range(n)]
            for (i, k, l, _), h in zip(self.hess, Hs):
                dd = INTERVAL.pow_int(d[k], 2) if k == l else INTERVAL.mul(d[k], d[l])
                t = INTERVAL.mul(h, dd)
                if k == l:
                    t = Interval(t.lo / 2, t.hi / 2)  # exact: a power of two
                R[i] = INTERVAL.add(R[i], t)
        A1, eA = _mm(M, a.A)
        T, eT = _mm(M, a.Q)
        sm, sr = _mid_rad(a.slo, a.shi, n)
        dl, edl = _mv(delta, dabs)
        lin = _up(dl + edl + eA.sum(-1), n)
        Rlo, Rhi = _stack(R)
        # e, the new error terms, as a box
        eplo, ephi = _sum([-lin, elo, Rlo], False), _sum([lin, ehi, Rhi], True)
        # the new frame: QR of (M Q) diag(radius of S), columns by decreasing length
        Wm = T * sr.unsqueeze(1)
        order = torch.argsort(-torch.linalg.vector_norm(Wm, dim=1), dim=1)
        Wm = torch.gather(Wm, 2, order.unsqueeze(1).expand(N, n, n))
        Q1 = torch.linalg.qr(torch.nan_to_num(Wm))[0]
        Qi = Q1.transpose(1, 2)
        P, eP = _mm(Qi, Q1)
        E = _up((torch.eye(n, dtype=c.dtype) - P).abs() + eP, n)
        theta = _up(E.sum(-1).amax(-1), n)
        # S' = Qi ((M Q) S + e) + (Q'^-1 - Qi) ((M Q) S + e), the first with the interval
        # matrix Qi (M Q) = K, whose near-triangular form is what keeps S' from wrapping
        K, eK = _mm(Qi, T)
        eK = _up(eK + _mm(Qi.abs(), eT)[0], n)
        z, ez = _mv(K, sm)
        em, er = _mid_rad(eplo, ephi, n)
        ze, eze = _mv(Qi, em)
        zr = _up(_mv(K.abs(), sr)[0] + _mv(eK, sm.abs() + sr)[0] + ez + _mv(Qi.abs(), er)[0] + eze, n)
        # ||(M Q) S + e||_inf, for the Neumann term
        y, ey = _mv(T, sm)
        yr = _up(_mv(T.abs(), sr)[0] + _mv(eT, sm.abs() + sr)[0] + ey, n)
        ybig = _up((y.abs() + yr + em.abs() + er).amax(-1), n)
        qnorm = _up(Qi.abs().sum(-1).amax(-1), n)
        neumann = torch.where(theta < 0.5, _up(theta / (1 - theta), n) * qnorm * ybig * (1 + 8 * _U), torch.inf)
        zr = _up(zr + neumann.unsqueeze(1), n)
        slo, shi = _sum([z, ze, -zr], False), _sum([z, ze, zr], True)
        return Affine(c1, A1, Q1, slo, shi)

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
        r = [Interval(*_ulp(lo[:, d] - c[:, d], hi[:, d] - c[:, d])) for d in range(n)]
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
            dm = [Interval(*_ulp(Xlo[:, d] - m[:, d], Xhi[:, d] - m[:, d])) for d in range(n)]
            step_mv = [INTERVAL.add(Fm[i], v) for i, v in enumerate(_matvec(D, dm))]
            J = _matmul(D, J)
            C = self.f(Clo, Chi)
            comp_mv = [INTERVAL.add(C[i], v) for i, v in enumerate(_matvec(J, r))]
            X = [_meet(_meet(F[i], step_mv[i]), comp_mv[i]) for i in range(n)]
            nlo, nhi = _stack(X)
            if aff is not None:
                aff = self.affine_step(aff, Xlo, Xhi)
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


def widths(system: System, lo, hi, steps: int, affine: bool = True) -> np.ndarray:
    """The median over the boxes [lo, hi] (torch, float64) of the widest side of their
    enclosure of f^j, for j = 1..steps (NaN once no box steps any more: left S or no
    longer finite): how fast enclosures wrap, with or without the affine form."""
    out = np.full(steps, np.nan)

    def visit(j, idx, L, U, safe, aff):
        out[j - 1] = float((U - L).amax(1).median())
        return torch.zeros(idx.numel(), dtype=torch.bool)

    Reach(system, affine=affine).run(lo, hi, steps, visit)
    return out
