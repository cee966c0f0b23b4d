"""A symbolic Lyapunov candidate L as a certificate core (ours, beyond the paper; the book's
chapter 18, "A Lyapunov candidate as a core").

The shell form's proof does not use that W_N is a network: with E = {V_P <= c2} a certified
quadratic safe ROA and a level l, if

    (L)  for all x in X with L(x) <= l and V_P(x) >= c2:
         L(f(x)) - L(x) <= -eps,  g(x) < 1,  f(x) in X,

then {x in X : L(x) <= l} ∪ E is a safe ROA (the proof of (s), L in place of W_N). Energy
functions of power systems (Chiang, the source of the paper's 4-D example) decrease by O(dt)
per step, and bounding L(f(x)) - L(x) as the difference of two enclosures loses that
cancellation to their widths. So the difference is bounded with its factor h explicit
(h = dt, or 1 for a map; F = (f(x) - x) / h):

    L(f(x)) - L(x) = h grad L(x) . F(x) + h^2 int_0^1 (1 - t) F^T D^2 L(x + t h F) F dt
                   in  h [G](X) + h^2 / 2 [F^T D^2 L(Y) F](X),

G = expand(grad L . F), whose terms cancel symbolically where the dynamics conserve L (the
undamped swing), and Y ⊇ the segments [x, f(x)], the hull of X and [f](X). The level is found
by bisection over fixed-level proofs (`verify.bisection`): the best-first level search stalls
on such a function, whose decrease is small everywhere.

With disturbances (x+ = f(x, theta), theta in Theta at every step) the boxes are X x Theta:
F, G and f depend on theta, L and its Hessian on x alone (Y is the hull of the x part and of
[f](X, Theta)), and (L) holding on X x Theta gives it for every theta_k, as the proof needs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp
import torch

from ..enclosures.bounds import INTERVAL, Interval, SymbolicFunction, interval_extension
from ..problem.systems import System
from ..search.verify import Budget, Condition, Limit, bisection, verify
from .certificate import decrease, symbolic_functions

L_NAME = "(L) L <= l, V_P >= c2 => L(f) - L <= -eps, g < 1, f in X"


@dataclass(frozen=True, eq=False)
class StepDifference:
    """L(f(x)) - L(x) as a bounded function (see the module docstring)."""

    L: sp.Expr
    system: System
    name: str = "L(f(x)) - L(x)"
    parts: dict = field(init=False, repr=False)

    def __post_init__(self):
        s, axes = self.system.states, self.system.axes
        # exact arithmetic: every float constant as the rational it is, so that F and G are
        # (f(x) - x) / h and grad L . F exactly, not up to the rounding of their coefficients
        exact = lambda e: e.replace(lambda a: a.is_Float, lambda a: sp.Rational(a))  # noqa: E731
        f = [exact(fi) for fi in self.system.f]
        h = sp.Rational(self.system.dt) if self.system.dt else sp.Integer(1)
        F = [sp.expand((fi - xi) / h) for fi, xi in zip(f, s)]
        G = sp.expand(sum(sp.diff(self.L, xi) * Fi for xi, Fi in zip(s, F)))
        H = [(k, l, sp.diff(self.L, s[k], s[l])) for k in range(len(s)) for l in range(k, len(s))]
        diff = self.L.subs(dict(zip(s, f)), simultaneous=True) - self.L
        object.__setattr__(self, "parts", {"h": float(h), "F": F, "G": SymbolicFunction(G, axes, "G"), "axes": axes,
                                           "H": [t for t in H if t[2] != 0],
                                           "diff": SymbolicFunction(diff, axes, self.name)})

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.parts["diff"](x)

    def point(self, x) -> float:
        return self.parts["diff"].point(x)

    def bounds(self, lo, hi):
        L, U, _ = self.bounds_and_widths(lo, hi)
        return L, U

    def bounds_and_widths(self, lo, hi):
        p, s, n = self.parts, self.system.states, self.system.n
        nat = p["diff"].natural(lo, hi)
        GL, GU, widths = p["G"].bounds_and_widths(lo, hi)
        h = INTERVAL.const(p["h"], Interval(lo[:, 0], hi[:, 0]))
        first = INTERVAL.mul(h, Interval(GL, GU))
        if p["H"]:
            fx = interval_extension(list(self.system.f), p["axes"], lo, hi)
            ylo = torch.minimum(lo[:, :n], torch.stack([v.lo for v in fx], 1))
            yhi = torch.maximum(hi[:, :n], torch.stack([v.hi for v in fx], 1))
            Fv = interval_extension(p["F"], p["axes"], lo, hi)
            Hv = interval_extension([e for *_, e in p["H"]], s, ylo, yhi)
            quad = None
            for (k, l, _), hkl in zip(p["H"], Hv):
                ff = INTERVAL.pow_int(Fv[k], 2) if k == l else INTERVAL.mul(Fv[k], Fv[l])
                t = INTERVAL.mul(hkl, ff)
                t = Interval(t.lo / 2, t.hi / 2) if k == l else t  # 1/2 F^T H F: halves exact
                quad = t if quad is None else INTERVAL.add(quad, t)
            first = INTERVAL.add(first, INTERVAL.mul(INTERVAL.mul(h, h), quad))
        return torch.maximum(nat[0], first.lo), torch.minimum(nat[1], first.hi), widths * p["h"]


def lyapunov_functions(system: System, L: sp.Expr, P) -> dict:
    """The functions condition (L) refers to, by name."""
    return {"L": SymbolicFunction(L, system.axes, "L(x)"), "dL": StepDifference(L, system),
            **symbolic_functions(system, P)}


def condition_L(system: System, fns: dict, c2: float, level: float | None = None, eps: float = 1e-6) -> Condition:
    """(L) on X, or on X x Theta for a system with disturbances."""
    prem = [Limit("V", lo=c2)] + ([] if level is None else [Limit("L", hi=level)])
    return Condition(fns, *system.X_Theta, prem, decrease(system, eps, "dL"), name=L_NAME)


@dataclass
class LyapunovCore:
    """A certified level of L: {x in X : L(x) <= level} ∪ {V_P <= c2} is a safe ROA, proved
    by `result` (its leaf boxes re-proved by `safedoa check`); level = -inf when none was."""

    L: sp.Expr
    level: float
    result: object
    search: object

    def summary(self) -> dict:
        s = self.search
        return {"expr": str(self.L), "level": self.level, "first_failed": s.upper,
                "verifications": s.verifications, "boxes": s.stats.boxes, "search_s": s.stats.total_s,
                "status": None if self.result is None else self.result.status}


def find_lyapunov_level(system: System, L: sp.Expr, P, c2: float, top: float, eps: float = 1e-6,
                        rel_tol: float = 0.02, budget: Budget = Budget(boxes=400_000), progress: bool = False):
    """The largest level of L in [0, top] (within rel_tol) at which (L) is proved: bisection
    over fixed-level proofs under `budget` each (counts, not time), then the proof at that
    level again, keeping its leaves."""
    cond = condition_L(system, lyapunov_functions(system, L, P), c2, eps=eps)
    search = bisection(cond, "L", 0.0, top, rel_tol=rel_tol, budget=budget, progress=progress)
    level, result = -float("inf"), None
    if search.lower > 0:
        result = verify(cond.with_premise(Limit("L", hi=search.lower)), budget, progress=progress)
        if result.status == "verified":
            level = search.lower
    return LyapunovCore(L, level, result, search)
