"""The evidence of the quadratic core: {V_P <= c2_quadratic} is a safe ROA beside (q), by the
closed form of c1 (the paper's Section X-A, derived again) and exact rational tests of the
sets' extents. The engine's twin is `safedoa.certificates.quadratic`.
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from .functions import Checker
from .intervals import I, dot, evaluate, up

SEARCH_DEPTH, SEARCH_BOXES = 80, 50_000_000  # (q) without leaves: bisections and sub-boxes from X (counts)
SEARCH_DIMENSIONS = 4  # ... in X (x Theta) of at most this many dimensions (older certificates: 2-D and 3-D)
EPS_C1 = 5e-4  # the checker's margin in the closed form of c1: d = lambda_min(Q) - EPS_C1 (certify's: 1e-3)
INFLATE = 1e-6  # B = [-R, R] is checked inflated by this relative margin, so that {V_P <= c1} lies in it
PER_AXIS = {1: 256, 2: 48, 3: 14, 4: 7}  # sub-boxes of B per axis for its bounds (3 in more dimensions)
MAX_BOXES = 1_000_000  # boxes of one grid over B (x Theta) or Theta: fewer per axis in many dimensions


def per_axis(d: int, table: dict = PER_AXIS) -> int:
    """Sub-boxes per axis of a grid in d dimensions: the table's (3 beyond it), fewer where
    k^d would pass MAX_BOXES (at least 1), so that the grid is bounded in any dimension."""
    k = table.get(d, 3)
    while k > 1 and k**d > MAX_BOXES:
        k -= 1
    return k


def quadratic_core(checker: Checker, claim, st) -> tuple[str, str] | None:
    """(obligation, why) where {V_P <= c2_quadratic} is not, beside (q), a safe ROA of the
    statement's system, or None (`claim`: a `reader.Claim` whose levels are finite, c1 > 0). Section X-A, derived again: P solves A^T P A - P = -Q with Q = I up to a residual
    rho (A = Df(0) from f), which lowers d = 1 - rho - EPS_C1; B = [-R, R] (R recorded,
    inflated by INFLATE) lies in S and eta_B bounds the Hessians of f on it (own interval
    bounds on a grid of sub-boxes); c1 <= min(a1, a2) of the closed form, so {V_P <= c1} lies
    in B and V_P decreases on it; and {V_P <= c2_quadratic} lies in X where c2_quadratic > c1."""
    P, n = claim.P, st.n
    c1, c2 = claim.c1, claim.c2_quadratic
    Pinv = _inverse_diagonal(P)  # exact, in rationals: None where P is not positive definite
    if Pinv is None:
        return "P", "P is not symmetric positive definite"
    lam, U = np.linalg.eigh(P)
    # the leaves of (q) cover X: the shell c1 <= V_P <= c2 must lie in it (the extent of {V_P <= c}
    # along x_i is sqrt(c (P^-1)_ii), compared in exact arithmetic); {V_P <= c1} needs only B
    if c2 > c1 and not all(Fraction(c2) * q <= Fraction(min(-a, b)) ** 2 for q, a, b in zip(Pinv, st.lo, st.hi)):
        return "E in X", f"{{V_P <= {c2:.6g}}} does not lie in X"
    root, iroot = U @ np.diag(np.sqrt(lam)) @ U.T, U @ np.diag(1 / np.sqrt(lam)) @ U.T
    T_lo, T_hi = checker.Theta
    if checker.theta:  # lambda_min(Q(theta)) and |P^1/2 A(theta) P^-1/2| bounded over Theta
        q_min, A_norm = _over_theta(checker, P, root, iroot, T_lo, T_hi)
    else:  # Q = I up to the residual rho of A^T P A - P = -Q
        zero = {s: I(np.zeros(1), np.zeros(1)) for s in st.states}
        A = np.array([[float(np.mean([v.lo, v.hi])) for v in (evaluate(e, zero, (1,)) for e in row)] for row in checker.Df])
        q_min, A_norm = 1 - np.linalg.norm(A.T @ P @ A - P + np.eye(n), 2), np.linalg.norm(root @ A @ iroot, 2)
    R = claim.B_radius * (1 + INFLATE)
    if not np.all(np.isfinite(R) & (R > 0)):
        return "closed form", f"B = [-R, R], R = {claim.B_radius.tolist()}: not finite and > 0"
    blo, bhi = _grid(-R, R, per_axis(n))
    if any(checker.bounds(f"g{j}", blo, bhi).hi.max() >= 1 for j in range(len(st.g))):
        return "closed form", f"B = [-R, R], R = {R.tolist()}, is not inside S"
    blo, bhi = _grid(np.concatenate([-R, T_lo]), np.concatenate([R, T_hi]), per_axis(n + len(T_lo)))
    env, M = checker.env(blo, bhi), np.zeros((n, n, n))  # M_i >= |Hessian of f_i| entrywise on B (x Theta)
    for i, a, b, H in checker.hessians():
        v = evaluate(H, env, (len(blo),))
        M[i, a, b] = M[i, b, a] = np.max(np.maximum(np.abs(v.lo), np.abs(v.hi)))
    eta = np.array([np.linalg.norm(Mi, 2) for Mi in M]) * (1 + 1e-12)
    alpha = np.linalg.norm(P, 2) * float(eta @ eta) / (4 * lam[0])
    beta = np.linalg.norm(np.abs(root) @ eta) * A_norm
    d = q_min - EPS_C1
    if not (d > 0 and math.isfinite(alpha) and math.isfinite(beta)):
        return "closed form", f"V_P does not decrease near 0 by the closed form (lambda_min(Q) - {EPS_C1} = {d:.6g})"
    a1 = math.inf if alpha == 0 else ((-beta + math.sqrt(beta**2 + 4 * alpha * d)) / (2 * alpha)) ** 2
    inside = all(Fraction(c1) * q <= Fraction(r) ** 2 for q, r in zip(Pinv, R))  # {V_P <= c1} in B, exactly
    if not (c1 <= a1 and inside):
        return "closed form", f"c1 = {c1:.6g} is above the closed form of Section X-A (a1 = {a1:.6g}, or {{V_P <= c1}} not in B)"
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
    lo, hi = _grid(T_lo, T_hi, per_axis(len(T_lo), THETA_PER_AXIS))
    env = {t: I(lo[:, k], hi[:, k]) for k, (t, _, _) in enumerate(checker.theta)}
    at0 = {x: 0 for x in checker.states}
    A = [[evaluate(e.xreplace(at0), env, (len(lo),)) for e in row] for row in checker.Df]
    Pk = [[I(np.full(len(lo), v), np.full(len(lo), v)) for v in row] for row in P.tolist()]  # floats: exact
    PA = [[dot([Pk[i][k] for k in range(n)], [A[k][j] for k in range(n)]) for j in range(n)] for i in range(n)]
    M = [[Pk[i][j] - dot([A[k][i] for k in range(n)], [PA[k][j] for k in range(n)]) for j in range(n)]
         for i in range(n)]
    Mlo, Mhi = (np.stack([np.stack([getattr(v, e) for v in row], 1) for row in M], 1) for e in ("lo", "hi"))
    Mc, Mr = (Mlo + Mhi) / 2, (Mhi - Mlo) / 2
    Mc, Mr = (Mc + np.swapaxes(Mc, 1, 2)) / 2, np.maximum(Mr, np.swapaxes(Mr, 1, 2))
    scale = np.linalg.norm(Mc, axis=(1, 2))
    q = np.linalg.eigvalsh(Mc)[:, 0] - np.linalg.norm(Mr, axis=(1, 2)) * (1 + 1e-12) - 1e-12 * n * scale
    Alo, Ahi = (np.stack([np.stack([getattr(v, e) for v in row], 1) for row in A], 1) for e in ("lo", "hi"))
    Ac, Ar = (Alo + Ahi) / 2, up((Ahi - Alo) / 2)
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


