"""The neural certificate of Section IX-B: levels 0 < w1 < w2 with

    (a) x in X, W_N(x) <= w1                =>  V_P(x) <= c2
    (b) x in X, V_P(x) <= c2                =>  W_N(x) <= w2
    (c) x in X, w1 <= W_N(x) <= w2          =>  W_N(f(x)) - W_N(x) <= -eps, g(x) < 1, f(x) in X

Then {x in X : W_N(x) <= w2} is a safe ROA (Proposition): trajectories from it stay in it and
in S, and reach {W_N <= w1}, inside the quadratic safe ROA {V_P <= c2}.

Each level is found directly by the engine (`verify.level_search`), no bisection:

- w1 = the largest level for (a): inf{W_N(x) : V_P(x) > c2}, certified from below;
- w2 = the largest level for (c) from w1: inf{W_N(x) : W_N >= w1, conclusion of (c) fails};
- (b) needs max{W_N(x) : V_P(x) <= c2} <= w2, a certified upper bound of that maximum
  (`verify.level_search` of -W_N with a conclusion that never holds).

If (b) fails at c2 (the maximum exceeds w2), c2 is lowered: every level of V_P between c1 and
c2 is itself a safe ROA, and a lower c2 lowers the maximum in (b) (and w1).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from .bounds import SymbolicFunction
from .netbounds import NetworkFunction
from .network import MLP
from .quadratic import quadratic_form
from .systems import System
from .verify import (VERIFIED, Budget, Condition, LevelResult, Limit, Result, level_search,
                     verify, bisection)


@dataclass(frozen=True, eq=False)
class Negated:
    """-h for a bounded function h (for maxima found as minima)."""

    fn: object
    name: str = ""

    def __call__(self, x):
        return -self.fn(x)

    def point(self, x):
        return -self.fn.point(x)

    @property
    def has_tight(self):
        return getattr(self.fn, "has_tight", False)

    def bounds_and_widths(self, lo, hi, tight: bool = False):
        L, U, w = self.fn.bounds_and_widths(lo, hi, tight) if tight else self.fn.bounds_and_widths(lo, hi)
        return -U, -L, w

    def bounds(self, lo, hi):
        L, U, _ = self.bounds_and_widths(lo, hi)
        return L, U


def functions(system: System, mlp: MLP, P: np.ndarray, crown: bool = True) -> dict:
    """Every scalar function the three conditions refer to, by name."""
    s = system.states
    out = {"W": NetworkFunction(mlp, "W", s, crown=crown, name="W_N(x)"),
           "dW": NetworkFunction(mlp, "dW", s, system.f, crown=crown, name="W_N(f(x)) - W_N(x)"),
           "V": SymbolicFunction(quadratic_form(P, s), s, "V_P(x)")}
    out["negW"] = Negated(out["W"], "-W_N(x)")
    for j, gj in enumerate(system.g):
        out[f"g{j}"] = SymbolicFunction(gj, s, f"g{j}(x)")
    for i, fi in enumerate(system.f):
        out[f"f{i}"] = SymbolicFunction(fi, s, f"f{i}(x)")
    return out


def condition_a(system, fns, c2, w1=None) -> Condition:
    prem = [] if w1 is None else [Limit("W", hi=w1)]
    return Condition(fns, system.lo, system.hi, prem, [Limit("V", hi=c2)], name="(a) W_N <= w1 => V_P <= c2")


def condition_b(system, fns, c2, w2) -> Condition:
    return Condition(fns, system.lo, system.hi, [Limit("V", hi=c2)], [Limit("W", hi=w2)],
                     name="(b) V_P <= c2 => W_N <= w2")


def condition_c(system, fns, w1, w2=None, eps: float = 1e-6) -> Condition:
    prem = [Limit("W", lo=w1)] + ([] if w2 is None else [Limit("W", hi=w2)])
    concl = [Limit("dW", hi=-eps)]
    concl += [Limit(f"g{j}", hi=1.0, strict=True) for j in range(len(system.g))]
    concl += [Limit(f"f{i}", lo=float(system.lo[i]), hi=float(system.hi[i])) for i in range(system.n)]
    return Condition(fns, system.lo, system.hi, prem, concl,
                     name="(c) w1 <= W_N <= w2 => W_N(f) - W_N <= -eps, g < 1, f in X")


def check_levels(system: System, mlp: MLP, P: np.ndarray, c2: float, w1: float, w2: float,
                 eps: float = 1e-6, budget: Budget = Budget(), progress: bool = False,
                 crown: bool = True) -> dict:
    """Verify (a), (b), (c) at the given levels: {"a": Result, "b": Result, "c": Result}."""
    if not (0 < w1 < w2):
        raise ValueError(f"levels must satisfy 0 < w1 < w2, got w1 = {w1}, w2 = {w2}")
    fns = functions(system, mlp, P, crown)
    conds = {"a": condition_a(system, fns, c2, w1), "b": condition_b(system, fns, c2, w2),
             "c": condition_c(system, fns, w1, w2, eps)}
    return {k: verify(c, budget, progress=progress) for k, c in conds.items()}


@dataclass
class NeuralLevels:
    """Certified levels (all three conditions hold at c2, w1, w2) and how they were found."""

    c2: float
    w1: float
    w2: float
    eps: float
    w2_b: float  # certified upper bound of max{W_N : V_P <= c2}; (b) holds for w2 >= w2_b
    searches: dict = field(default_factory=dict)  # name -> LevelResult
    c2_steps: list = field(default_factory=list)
    time_s: float = 0.0

    @property
    def valid(self) -> bool:
        return 0 < self.w1 < self.w2 and self.w2_b <= self.w2

    def summary(self) -> dict:
        return {"c2": self.c2, "w1": self.w1, "w2": self.w2, "eps": self.eps, "w2_b": self.w2_b,
                "valid": self.valid, "c2_steps": self.c2_steps, "time_s": self.time_s,
                "searches": {k: v.summary() for k, v in self.searches.items()}}


def _max_W(system, fns, c2, rel_tol, budget) -> LevelResult:
    """Certified upper bound of max{W_N(x) : x in X, V_P(x) <= c2}: -(lower bound of min -W_N)."""
    never = Condition(fns, system.lo, system.hi, [Limit("V", hi=c2)], [Limit("negW", lo=math.inf)],
                      name="max W_N on V_P <= c2")
    cap = -fns["W"].point(np.zeros(system.n))  # 0 is in the premise: min(-W_N) <= -W_N(0)
    return level_search(never, "negW", cap=cap, rel_tol=rel_tol, budget=budget)


def find_levels(system: System, mlp: MLP, P: np.ndarray, c2: float, c1: float = 0.0,
                eps: float = 1e-6, rel_tol: float = 1e-3, method: str = "direct",
                budget: Budget = Budget(), progress: bool = False, crown: bool = True,
                max_c2_steps: int = 8) -> NeuralLevels:
    """The largest certified w2 (and w1, c2) for the network (module docstring).

    `method` "direct" uses level searches; "bisection" finds w1 and w2 by the paper's
    bisection with restarts (for comparison)."""
    if method not in ("direct", "bisection"):
        raise ValueError(f"method must be 'direct' or 'bisection', got {method!r}")
    t0 = time.perf_counter()
    fns = functions(system, mlp, P, crown)
    steps, searches = [], {}
    top = 1.0 + abs(mlp.point(np.zeros(system.n)))  # W_N is near 1 at the edge of the DOA
    for _ in range(max_c2_steps):
        a = condition_a(system, fns, c2)
        if method == "direct":
            la = level_search(a, "W", cap=top, rel_tol=rel_tol, budget=budget, progress=progress)
        else:
            la = bisection(a, "W", 0.0, top, rel_tol=rel_tol, budget=budget, progress=progress)
        w1 = la.lower
        mb = _max_W(system, fns, c2, rel_tol, budget)
        w2_b = -mb.lower
        c = condition_c(system, fns, w1, eps=eps)
        if method == "direct":
            lc = level_search(c, "W", cap=top, rel_tol=rel_tol, budget=budget, progress=progress)
        else:
            lc = bisection(c, "W", w1, top, rel_tol=rel_tol, budget=budget, progress=progress)
        w2 = lc.lower
        searches = {"a": la, "b": mb, "c": lc}
        steps.append({"c2": c2, "w1": w1, "w2": w2, "w2_b": w2_b})
        if w2_b <= w2 and w1 > 0:
            break
        # (b) fails: shrink c2 towards c1 (geometrically)
        c2 = max(c1, c2 * 0.8) if c2 * 0.8 > c1 else (c1 + c2) / 2
    return NeuralLevels(c2, w1, w2, eps, w2_b, searches, steps, time.perf_counter() - t0)
