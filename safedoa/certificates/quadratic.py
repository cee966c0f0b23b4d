"""The quadratic certificate of Section X-A: V_P(x) = x^T P x, c1, c2_max and c2.

- P solves A^T P A - P = -Q (Q = I).
- c1 = min(a1, a2) is the closed-form local level (Section X-A): for a box B = [-R, R]
  inside the safe set and eta_B with |h(x)| <= |x|^2 / 2 eta_B on B (h = f - A x),

      alpha = |P| |eta_B|^2 / (4 lambda_min(P)),  beta = | |P^1/2| eta_B | |P^1/2 A P^-1/2|,
      a1 = ((-beta + sqrt(beta^2 + 4 alpha d)) / (2 alpha))^2,  d = lambda_min(Q) - eps_c1,
      a2 = min_i R_i^2 / (P^-1)_ii.

  eta_B,i = |M_i|_2 where M_i bounds |Hessian of f_i| entrywise over B (interval arithmetic on
  a grid of sub-boxes: |h_i(x)| = |x^T H_i(z) x| / 2 <= |x|^2 |M_i|_2 / 2). B is chosen among
  boxes R = s sqrt(diag(P^-1)) (for which a2 = s^2) to make c1 largest, subject to B inside
  the safe set, proved by interval bounds of g over B.
- c2_max (Remark on c2_max): the largest c with {V_P <= c} inside X.
- c2: the largest level with  c1 <= V_P(x) <= c2  =>  V_P(f(x)) - V_P(x) <= -eps and
  g(x) < 1, on X, found by `level_search` (or by `bisection`, the paper's method) and then
  verified once more at the reported value, recording the leaf boxes.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields

import numpy as np
import scipy.linalg
import sympy as sp
import torch

from ..enclosures.bounds import Interval, SymbolicFunction, interval_extension
from ..problem.systems import System
from ..search.verify import VERIFIED, Budget, Condition, Limit, bisection, level_search, verify
from ..truth.values import lyapunov_matrix


def quadratic_form(P: np.ndarray, states) -> sp.Expr:
    x = sp.Matrix(states)
    return sp.expand((x.T * sp.Matrix(P.tolist()) * x)[0])


C2_MAX_MARGIN = 1e-9  # c2_max is lowered by this share, above the rounding of P^-1 in floats


def c2_max(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Remark on c2_max: c <= min_i min(-lo_i, hi_i)^2 / (P^-1)_ii, lowered by C2_MAX_MARGIN so
    that {V_P <= c} lies in X in exact arithmetic too (as `safedoa check` proves it)."""
    Pinv = np.linalg.inv(P)
    return float(np.min(np.minimum(-lo, hi) ** 2 / np.diag(Pinv))) * (1 - C2_MAX_MARGIN)


def _sub_boxes(R: np.ndarray, per_axis: int):
    edges = [np.linspace(-r, r, per_axis + 1) for r in R]
    lows = np.meshgrid(*[e[:-1] for e in edges], indexing="ij")
    highs = np.meshgrid(*[e[1:] for e in edges], indexing="ij")
    lo = torch.from_numpy(np.stack([m.ravel() for m in lows], 1))
    hi = torch.from_numpy(np.stack([m.ravel() for m in highs], 1))
    return lo, hi


def _per_axis(n: int) -> int:
    return {1: 256, 2: 48, 3: 14, 4: 7}.get(n, 3)


def _abs_max(iv: Interval) -> float:
    return float(torch.maximum(iv.lo.abs(), iv.hi.abs()).max())


def _boxes_with_theta(system: System, R: np.ndarray):
    """Sub-boxes of B x Theta, B = [-R, R] (B alone without disturbances), and the symbols
    of their axes."""
    lo_T, hi_T = system.Theta if system.disturbances else (np.zeros(0), np.zeros(0))
    n, p = system.n, len(lo_T)
    k = _per_axis(n + p)
    edges = [np.linspace(-r, r, k + 1) for r in R] + [np.linspace(a, b, k + 1) for a, b in zip(lo_T, hi_T)]
    lows = np.meshgrid(*[e[:-1] for e in edges], indexing="ij")
    highs = np.meshgrid(*[e[1:] for e in edges], indexing="ij")
    lo = torch.from_numpy(np.stack([m.ravel() for m in lows], 1))
    hi = torch.from_numpy(np.stack([m.ravel() for m in highs], 1))
    return system.axes, lo, hi


def eta(system: System, R: np.ndarray) -> np.ndarray:
    """eta_B for B = [-R, R]: eta_i = |M_i|_2, M_i >= |Hessian of f_i in x| entrywise on B
    (on B x Theta, with disturbances)."""
    if system.disturbances:
        symbols, lo, hi = _boxes_with_theta(system, R)
        hessians = [sp.hessian(e, system.states) for e in system.f]
    else:
        (symbols, (lo, hi)), hessians = (system.states, _sub_boxes(R, _per_axis(system.n))), system.hessians
    out = []
    for H in hessians:
        M = np.array([[_abs_max(interval_extension(H[j, k], symbols, lo, hi)) if H[j, k] != 0 else 0.0
                       for k in range(system.n)] for j in range(system.n)])
        out.append(np.linalg.norm(M, 2))
    return np.array(out)


def box_is_safe(system: System, R: np.ndarray) -> bool:
    """Is B = [-R, R] inside S = {g_j < 1 for all j}? (rigorous, interval bounds)."""
    if not system.g:
        return True
    lo, hi = _sub_boxes(R, _per_axis(system.n))
    return all(float(interval_extension(gj, system.states, lo, hi).hi.max()) < 1 for gj in system.g)


def c1_closed_form(P: np.ndarray, A: np.ndarray, eta_B: np.ndarray, R: np.ndarray,
                   Q: np.ndarray | None = None, eps_c1: float = 1e-3, q_min: float | None = None,
                   A_norm: float | None = None) -> tuple[float, float, float]:
    """(c1, a1, a2) of Section X-A. With disturbances, `q_min` <= lambda_min(Q(theta)) and
    `A_norm` >= |P^1/2 A(theta) P^-1/2| over Theta take the place of those of Q and A."""
    Q = np.eye(len(A)) if Q is None else Q
    d = (float(np.linalg.eigvalsh(Q)[0]) if q_min is None else q_min) - eps_c1
    lam = np.linalg.eigvalsh(P)
    Ph = scipy.linalg.sqrtm(P).real
    Phi = np.linalg.inv(Ph)
    alpha = np.linalg.norm(P, 2) * float(eta_B @ eta_B) / (4 * lam[0])
    beta = np.linalg.norm(np.abs(Ph) @ eta_B) * (np.linalg.norm(Ph @ A @ Phi, 2) if A_norm is None else A_norm)
    if alpha == 0:  # linear system: any box is a local ROA as far as a1 goes
        a1 = math.inf
    else:
        a1 = ((-beta + math.sqrt(beta**2 + 4 * alpha * d)) / (2 * alpha)) ** 2
    a2 = float(np.min(R**2 / np.diag(np.linalg.inv(P))))
    return min(a1, a2), a1, a2


@dataclass
class QuadraticCertificate:
    system: str
    P: np.ndarray
    c1: float
    c2_max: float
    c2: float
    eps: float
    B_radius: list
    method: str
    status: str  # of the final verification at c2
    leaves: int
    min_margin: float
    c2_upper: float  # counterexample-backed upper bound of the optimal c2
    counterexample: list | None
    times: dict = field(default_factory=dict)
    boxes: int = 0
    leaf_boxes: tuple | None = field(default=None, repr=False)  # (lo, hi, kind): they prove c1 <= V_P <= c2 => ...
    theta: dict | None = None  # with disturbances: Theta, the proof of one P for all theta, q_min, A_norm

    @classmethod
    def of(cls, summary: dict) -> "QuadraticCertificate":
        """The certificate a `summary` (as a certificate file records it) describes."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in summary.items() if k in names} | {"P": np.asarray(summary["P"], dtype=float)})

    def summary(self) -> dict:
        return {"system": self.system, "P": self.P.tolist(), "c1": self.c1, "c2_max": self.c2_max,
                "c2": self.c2, "c2_upper": self.c2_upper, "eps": self.eps, "B_radius": self.B_radius,
                "method": self.method, "status": self.status, "leaves": self.leaves,
                "min_margin": self.min_margin, "counterexample": self.counterexample,
                "boxes": self.boxes, "time_s": self.times.get("total_s"), "times": self.times} \
            | ({"theta": self.theta} if self.theta is not None else {})


def best_c1(system: System, P: np.ndarray, eps_c1: float = 1e-3, samples: int = 40, robust: dict | None = None):
    """Choose B = [-s r, -s r], r = sqrt(diag(P^-1)), inside S, maximising c1. Returns (c1, R).
    `robust`: {"A": A(theta_0), "q_min": ..., "A_norm": ...} for a system with disturbances
    (`c1_closed_form`)."""
    r = np.sqrt(np.diag(np.linalg.inv(P)))
    # the largest safe s, by bisection on a rigorous check (geometric bracket first)
    s_hi = float(np.max(np.abs(system.domain))) / float(r.min()) * 4
    s_lo = 0.0
    if not box_is_safe(system, s_hi * r):
        for _ in range(40):
            mid = (s_lo + s_hi) / 2 if s_lo > 0 else s_hi / 2
            if box_is_safe(system, mid * r):
                s_lo = mid
            else:
                s_hi = mid
            if s_lo > 0 and s_hi - s_lo < 1e-3 * s_hi:
                break
        s_cap = s_lo
    else:
        s_cap = s_hi
    best = (0.0, None)
    for s in np.geomspace(s_cap * 1e-3, s_cap, samples):
        R = s * r
        if robust is None:
            c1, _, _ = c1_closed_form(P, system.A, eta(system, R), R, eps_c1=eps_c1)
        else:
            c1, _, _ = c1_closed_form(P, robust["A"], eta(system, R), R, eps_c1=eps_c1, q_min=robust["q_min"],
                                      A_norm=robust["A_norm"])
        if c1 > best[0]:
            best = (c1, R)
    return best


def quadratic_condition(system: System, P: np.ndarray, c1: float, eps: float) -> Condition:
    """c1 <= V_P(x) (and a level added by the caller) => dV(x) <= -eps and every g_j(x) < 1.
    With disturbances the boxes are X x Theta: dV = V_P(f(x, theta)) - V_P(x) for every theta
    (the premise and g depend on x alone)."""
    V = quadratic_form(P, system.states)
    fx = dict(zip(system.states, system.f))
    dV = V.xreplace(fx) - V  # no expansion: the tree stays small and so do the enclosures
    symbols = system.axes
    lo, hi = system.X_Theta
    functions = {"V": SymbolicFunction(V, symbols, "V_P"),
                 "dV": SymbolicFunction(dV, symbols, "V_P(f(x)) - V_P(x)")}
    conclusion = [Limit("dV", hi=-eps)]
    for j, gj in enumerate(system.g):
        functions[f"g{j}"] = SymbolicFunction(gj, symbols, f"g{j}")
        conclusion.append(Limit(f"g{j}", hi=1.0, strict=True))
    return Condition(functions, lo, hi, [Limit("V", lo=c1)], conclusion,
                     name=f"{system.name}: c1 <= V_P <= c2 => dV_P <= -eps, g < 1")


def quadratic_certificate(system: System, method: str = "direct", eps: float = 1e-4,
                          rel_tol: float = 1e-3, budget: Budget = Budget(), confirm: bool = False,
                          progress: bool = False) -> QuadraticCertificate:
    """P, c1, c2_max and a certified c2 for `system` (see the module docstring).

    With method "direct" the leaf boxes of the level search itself prove the condition at
    c2; `confirm` verifies once more from scratch at c2 (a second, independent run). With
    "bisection" the last verification at c2 is re-run to record its leaves.
    """
    if method not in ("direct", "bisection"):
        raise ValueError(f"method must be 'direct' or 'bisection', got {method!r}")
    t0 = time.perf_counter()
    theta, robust = None, None
    if system.disturbances and np.array_equal(*system.Theta):  # Theta a point: the system there
        system = system.at(system.Theta[0])
    if system.disturbances:  # one P for every theta, c1 from its worst case, the levels on X x Theta
        at0 = [sp.simplify(e.subs({x: 0 for x in system.states})) for e in system.f]
        if any(e != 0 for e in at0):  # c1's local argument needs f(0, theta) = 0 for every theta, not at samples
            raise ValueError(f"{system.name}: f(0, theta) is not identically 0 on Theta: f(0, theta) = {at0}")
        A0 = system.nominal().A
        P = lyapunov_matrix(A0)
        common = common_lyapunov(system, P)
        if common.status != "verified":
            raise ValueError(f"{system.name}: V_P is not proved a Lyapunov function for every theta: {common.why()}")
        robust = {"A": A0, "q_min": common.q_min, "A_norm": _A_norm(system, P)}
        theta = {"Theta": [[str(t), lo, hi] for t, lo, hi in system.disturbances],
                 "common_lyapunov": common.summary(), "q_min": common.q_min, "A_norm": robust["A_norm"]}
    else:
        P = lyapunov_matrix(system.A)
    c1, R = best_c1(system, P, robust=robust)
    if R is None or c1 <= 0:
        raise ValueError(f"{system.name}: no box B around 0 inside the safe set gives c1 > 0")
    cmax = c2_max(P, system.lo, system.hi)
    t_c1 = time.perf_counter()
    cond = quadratic_condition(system, P, c1, eps)
    if method == "direct":
        lv = level_search(cond, "V", cap=cmax, rel_tol=rel_tol, budget=budget, progress=progress)
    else:
        lv = bisection(cond, "V", c1, cmax, rel_tol=rel_tol, budget=budget, progress=progress)
    t_search = time.perf_counter()
    c2 = max(lv.lower, c1)  # c* >= c1 by its premise; a search stopped early may report less
    status, leaves, margin, boxes = VERIFIED, lv.leaves, lv.min_margin, lv.stats.boxes
    leaf_boxes = lv.leaf_boxes if c2 == lv.lower else None
    if method == "bisection" or confirm or leaf_boxes is None:
        final = verify(cond.with_premise(Limit("V", hi=c2)), budget, progress=progress)
        status, leaves, margin, leaf_boxes = final.status, final.leaves, final.min_margin, final.leaf_boxes
        boxes += final.stats.boxes
    t_end = time.perf_counter()
    times = {"c1_s": t_c1 - t0, "search_s": t_search - t_c1, "final_verify_s": t_end - t_search,
             "total_s": t_end - t0}
    return QuadraticCertificate(
        system=system.name, P=P, c1=c1, c2_max=cmax, c2=c2, eps=eps, B_radius=R.tolist(),
        method=method, status=status, leaves=leaves, min_margin=margin,
        c2_upper=lv.upper, counterexample=lv.counterexample, times=times, boxes=boxes, leaf_boxes=leaf_boxes,
        theta=theta)


PROOF_BOXES = 5_000_000  # at least this many boxes to prove a given certificate's level again: a count


def with_leaves(system: System, q: QuadraticCertificate, budget: Budget = Budget(),
                progress: bool = False) -> QuadraticCertificate:
    """`q` with the leaf boxes that prove c1 <= V_P <= c2 => dV_P <= -eps, g < 1 at its c2 (the
    independent checker re-proves them): its own, or, for a certificate read back from a file
    (which keeps only its summary), those of a verification at c2 under `budget`, at least
    `PROOF_BOXES` boxes."""
    import dataclasses

    if q.leaf_boxes is not None:
        return q
    cond = quadratic_condition(system, q.P, q.c1, q.eps).with_premise(Limit("V", hi=q.c2))
    res = verify(cond, dataclasses.replace(budget, boxes=max(budget.boxes, PROOF_BOXES)), progress=progress)
    if res.status != VERIFIED:
        raise ValueError(f"{system.name}: the quadratic certificate given (c2 = {q.c2:.6g}) is not proved again at "
                         f"its level ({res.status}: {res.reason or res.counterexample})")
    return dataclasses.replace(q, leaf_boxes=res.leaf_boxes)


# ---- disturbances: one P for every theta ---------------------------------------------------

@dataclass
class CommonLyapunov:
    """Whether A(theta)^T P A(theta) - P < 0 for every theta in Theta (A(theta) = D_x f(0,
    theta)): "verified" (every box of `boxes` proved), "falsified" (`counterexample`: a
    theta and an x with V_P(A(theta) x) > V_P(x), re-checked in floats) or "undecided" (a
    box still open at the depth or box budget)."""

    status: str
    boxes: int
    counterexample: dict | None = None
    q_min: float = -math.inf  # verified: lambda_min(P - A(theta)^T P A(theta)) >= q_min > 0 on Theta

    def why(self) -> str:
        c = self.counterexample
        if c is None:
            return f"{self.status} after {self.boxes} theta boxes"
        return (f"at theta = {np.round(c['theta'], 6).tolist()}, x = {np.round(c['x'], 6).tolist()}: "
                f"V_P(A(theta) x) - V_P(x) = {c['increase']:.4g} > 0")

    def summary(self) -> dict:
        out = {"status": self.status, "boxes": self.boxes, "q_min": self.q_min}
        if self.counterexample is not None:
            out["counterexample"] = {k: np.asarray(v).tolist() for k, v in self.counterexample.items()}
        return out


def _negative_definite(lo: np.ndarray, hi: np.ndarray):
    """For each interval symmetric matrix [lo, hi] (N, n, n): is every matrix in it negative
    definite, and an upper bound of its largest eigenvalue. By congruence (Sylvester's law of
    inertia): with V the float eigenvectors of the centre, N = V^T M V is enclosed in
    interval arithmetic and proved strictly diagonally dominant with a negative diagonal
    (which also proves V nonsingular); then x^T M x = y^T N y <= lambda_max(N) |y|^2 <=
    lambda_max(N) |x|^2 / ||V||_2^2 for x = V y."""
    N, n, _ = lo.shape
    u = 2.0 ** -52
    Mc = (lo + hi) / 2
    Mr = np.maximum(hi - Mc, Mc - lo) * (1 + 4 * u) + 1e-300
    V = np.linalg.eigh((Mc + np.swapaxes(Mc, 1, 2)) / 2)[1]
    aV = np.abs(V)
    Vt = np.swapaxes(V, 1, 2)
    Nc = Vt @ Mc @ V
    g = (2 * n + 4) * u
    rad = (np.swapaxes(aV, 1, 2) @ (Mr + g * np.abs(Mc)) @ aV) * (1 + g) + 1e-300
    row = (np.abs(Nc) + rad).sum(2)  # the whole row of |N|: every float error below is a small share of it
    diag = np.diagonal(Nc, axis1=1, axis2=2) + np.diagonal(rad, axis1=1, axis2=2)
    off = row - np.abs(np.diagonal(Nc, axis1=1, axis2=2)) - np.diagonal(rad, axis1=1, axis2=2)
    # Gershgorin: every eigenvalue of N is below max_i N_ii + sum_(j != i) |N_ij|; the sums
    # and differences above err by at most (n + 6) 2^-52 |row|
    bound = diag + off + 2 * g * row + 1e-300
    ok = np.all(bound < 0, axis=1) & np.all(np.isfinite(bound), axis=1)
    G = Vt @ V  # ||V||_2^2 = lambda_max(V^T V) <= its largest row sum of |V^T V|, rounding included
    vn = (np.abs(G) + (n + 2) * u * (np.swapaxes(aV, 1, 2) @ aV)).sum(2).max(1) * (1 + (2 * n + 8) * u) + 1e-300
    top = np.where(ok, bound.max(1) / vn * (1 - 4 * u), np.inf)
    return ok, top


def common_lyapunov(system: System, P: np.ndarray, depth: int = 16, budget: int = 4096) -> CommonLyapunov:
    """Branch and bound over boxes of Theta: on each box, A(theta)^T P A(theta) - P is
    enclosed by the natural interval extension of its entries (sympy expressions in theta,
    expanded once) and proved negative definite (`_negative_definite`); a box that is not is
    bisected along its widest side, after checking its centre for a counterexample: an
    eigenvector x of a positive eigenvalue, kept when V_P(A(theta) x) - V_P(x) > 0 in plain
    floats. At most `depth` bisections and `budget` boxes."""
    P = np.asarray(P, float)
    n, theta = system.n, system.theta
    A = sp.Matrix(system.f).jacobian(system.states).subs({s: 0 for s in system.states})
    M = (A.T * sp.Matrix(P.tolist()) * A - sp.Matrix(P.tolist())).applyfunc(sp.expand)
    entries = [M[i, j] for i in range(n) for j in range(n)]
    lo_T, hi_T = system.Theta
    if not theta:
        lo_T, hi_T = np.zeros(0), np.zeros(0)
    todo = [(lo_T.copy(), hi_T.copy(), 0)]
    proved, worst = 0, -np.inf  # worst: the largest bound of lambda_max(A^T P A - P) over the proved boxes
    while todo:
        if proved + len(todo) > budget:
            return CommonLyapunov("undecided", proved + len(todo))
        blo = torch.from_numpy(np.array([b[0] for b in todo]).reshape(len(todo), -1))
        bhi = torch.from_numpy(np.array([b[1] for b in todo]).reshape(len(todo), -1))
        iv = [interval_extension(e, theta, blo, bhi) if e.free_symbols else None for e in entries]
        lo = np.stack([v.lo.numpy() if v is not None else np.full(len(todo), float(e))
                       for v, e in zip(iv, entries)], 1).reshape(-1, n, n)
        hi = np.stack([v.hi.numpy() if v is not None else np.full(len(todo), float(e))
                       for v, e in zip(iv, entries)], 1).reshape(-1, n, n)
        ok, top = _negative_definite(lo, hi)
        proved += int(ok.sum())
        worst = max(worst, float(top[ok].max(initial=-np.inf)))
        nxt = []
        for (blo_k, bhi_k, d), good in zip(todo, ok):
            if good:
                continue
            c = (blo_k + bhi_k) / 2
            cex = _increase_at(system, A, P, c)
            if cex is not None:
                return CommonLyapunov("falsified", proved + len(todo), cex)
            if d >= depth or len(c) == 0:
                return CommonLyapunov("undecided", proved + len(todo))
            k = int(np.argmax(bhi_k - blo_k))
            left_hi, right_lo = bhi_k.copy(), blo_k.copy()
            left_hi[k] = right_lo[k] = c[k]
            nxt += [(blo_k, left_hi, d + 1), (right_lo, bhi_k, d + 1)]
        todo = nxt
    return CommonLyapunov("verified", proved, q_min=-worst)


def _increase_at(system: System, A: sp.Matrix, P: np.ndarray, theta: np.ndarray) -> dict | None:
    """An x with V_P(A(theta) x) > V_P(x) at this theta, re-checked in floats, or None."""
    At = np.array(A.subs(dict(zip(system.theta, map(float, theta)))).tolist(), dtype=float)
    w, V = np.linalg.eigh(At.T @ P @ At - P)
    if w[-1] <= 0:
        return None
    x = V[:, -1] / np.abs(V[:, -1]).max()
    y = At @ x
    increase = float(y @ P @ y - x @ P @ x)
    scale = float(np.abs(P).sum() * (np.abs(At).sum() + 1) ** 2)
    if increase <= 1e-9 * scale:  # not clear of the rounding: let the bisection go on
        return None
    return {"theta": theta, "x": x, "increase": increase}


def _A_norm(system: System, P: np.ndarray, per_axis: int = 16) -> float:
    """An upper bound of |P^1/2 A(theta) P^-1/2|_2 over Theta: on each of per_axis^p boxes of
    Theta, A(theta) in Ac +- Ar (interval entries), and |Ph A Phi| <= |Ph Ac Phi| +
    | |Ph| Ar |Phi| | (float norms, as in `c1_closed_form`)."""
    lo_T, hi_T = system.Theta
    A = sp.Matrix(system.f).jacobian(system.states).subs({s: 0 for s in system.states})
    edges = [np.linspace(a, b, per_axis + 1) for a, b in zip(lo_T, hi_T)]
    lows = np.meshgrid(*[e[:-1] for e in edges], indexing="ij")
    highs = np.meshgrid(*[e[1:] for e in edges], indexing="ij")
    blo = torch.from_numpy(np.stack([m.ravel() for m in lows], 1))
    bhi = torch.from_numpy(np.stack([m.ravel() for m in highs], 1))
    n = system.n
    Alo, Ahi = np.zeros((len(blo), n, n)), np.zeros((len(blo), n, n))
    for i in range(n):
        for j in range(n):
            e = A[i, j]
            if e.free_symbols:
                iv = interval_extension(e, system.theta, blo, bhi)
                Alo[:, i, j], Ahi[:, i, j] = iv.lo.numpy(), iv.hi.numpy()
            else:
                Alo[:, i, j] = Ahi[:, i, j] = float(e)
    Ph = scipy.linalg.sqrtm(P).real
    Phi = np.linalg.inv(Ph)
    Ac, Ar = (Alo + Ahi) / 2, (Ahi - Alo) / 2
    return float(max(np.linalg.norm(Ph @ Ac[k] @ Phi, 2) + np.linalg.norm(np.abs(Ph) @ Ar[k] @ np.abs(Phi), 2)
                     for k in range(len(Ac))) * (1 + 1e-12))
