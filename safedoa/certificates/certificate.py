"""The neural certificate of Section X-B: levels w1 < w2 with

    (a) x in X, W_N(x) <= w1                =>  V_P(x) <= c2
    (b) x in X, V_P(x) <= c2                =>  W_N(x) <= w2
    (c) x in X, w1 <= W_N(x) <= w2          =>  W_N(f(x)) - W_N(x) <= -eps, g(x) < 1, f(x) in X

(with eps = 0, the decrease in (c) is strict: W_N(f(x)) - W_N(x) < 0)

Then {x in X : W_N(x) <= w2} is a safe ROA (Proposition): trajectories from it stay in it and
in S, and reach {W_N <= w1}, inside the quadratic safe ROA {V_P <= c2}. The paper asks for
0 < w1, presuming W_N(0) = 0; the argument needs only w1 < w2 (W_N is bounded below on the
compact X, and strictly decreasing on the compact shell, so the shell is left in finitely
many steps), so a trained W_N with a slightly negative minimum is certified as it is.
The union of the neural and the quadratic ROA is a safe ROA too.

Each level is found directly by the engine (`verify.level_search`), no bisection:

- w1 = the largest level for (a): inf{W_N(x) : V_P(x) > c2}, certified from below;
- w2 = the largest level for (c) from w1: inf{W_N(x) : W_N >= w1, conclusion of (c) fails};
- c2_b = the largest c2 for (b) at w2: inf{V_P(x) : W_N(x) > w2}.

If (b) fails (c2 > c2_b), c2 is lowered to c2_b and the three searches repeat (`find_levels`):
every level 0 < c <= c2 of V_P is itself a safe ROA.

The shell form (ours, beyond the paper; the book's chapter 18, "The shell form"): with
E = {V_P <= c2} the certified quadratic safe ROA and Omega = {x in X : W_N(x) <= w2}, one
condition

    (s) x in X, W_N(x) <= w2, V_P(x) >= c2  =>  W_N(f(x)) - W_N(x) <= -eps, g(x) < 1, f(x) in X

makes Omega ∪ E a safe ROA: from Omega - E, W_N drops by eps a step while the state stays in
Omega, safe and in X, so it reaches E in finitely many steps. (a) and (c) imply (s), so (s) is
weaker; it needs no w1, no (b) and never lowers c2, and one level search gives
w2 = inf{W_N(x) : V_P(x) >= c2, the conclusion of (s) fails at x} (`find_shell_level`).
`pipeline.certify` uses it by default (`form="shell"`): its region contains the paper form's.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..enclosures.bounds import SymbolicFunction
from ..enclosures.netbounds import NetworkFunction
from ..enclosures.network import MLP
from ..problem.systems import System
from ..search.verify import Budget, Condition, Limit, bisection, level_search, verify
from .quadratic import quadratic_form


def functions(system: System, mlp: MLP, P: np.ndarray, crown: bool | str = True) -> dict:
    """Every scalar function the three conditions refer to, by name. `crown` selects the
    linear bounds of W_N (see `netbounds.NetworkFunction`). W_N(f(x)) - W_N(x) is bounded
    by the mean-value form of the difference, never by CROWN on each term (which loses
    their cancellation: measured 1.2 to 2 times the time on the paper's 2-D networks,
    twice in 4-D); with `crown`, its tight stage takes the gradient of the difference
    from the Hessian of W_N on the segment [x, f(x)] (`netbounds.segment_gradient`)."""
    s, t = system.states, system.theta  # with disturbances, functions on boxes of X x Theta
    return {"W": NetworkFunction(mlp, "W", s, crown=crown, name="W_N(x)", theta=t),
            "dW": NetworkFunction(mlp, "dW", s, system.f, crown=bool(crown), name="W_N(f(x)) - W_N(x)", theta=t),
            **symbolic_functions(system, P)}


def symbolic_functions(system: System, P: np.ndarray) -> dict:
    """V_P, every g_j and every f_i as bounded functions, by name: of x, or, with
    disturbances, of (x, theta) (boxes of X x Theta; f_i alone depends on theta)."""
    s = system.axes
    return {"V": SymbolicFunction(quadratic_form(P, system.states), s, "V_P(x)"),
            **{f"g{j}": SymbolicFunction(gj, s, f"g{j}(x)") for j, gj in enumerate(system.g)},
            **{f"f{i}": SymbolicFunction(fi, s, f"f{i}(x)") for i, fi in enumerate(system.f)}}


def condition_a(system, fns, c2, w1=None) -> Condition:
    prem = [] if w1 is None else [Limit("W", hi=w1)]
    return Condition(fns, system.lo, system.hi, prem, [Limit("V", hi=c2)], name="(a) W_N <= w1 => V_P <= c2")


def condition_b(system, fns, c2, w2) -> Condition:
    return Condition(fns, system.lo, system.hi, [Limit("V", hi=c2)], [Limit("W", hi=w2)],
                     name="(b) V_P <= c2 => W_N <= w2")


def decrease(system, eps: float = 1e-6, name: str = "dW") -> list:
    """The conclusion of (c) and (s): W_N(f(x)) - W_N(x) <= -eps (eps = 0: strict < 0),
    every g_j(x) < 1, f(x) in X; with `name` "dL", that of (L) (`safedoa.certificates.lyapunov`)."""
    concl = [Limit(name, hi=-eps, strict=eps == 0)]
    concl += [Limit(f"g{j}", hi=1.0, strict=True) for j in range(len(system.g))]
    concl += [Limit(f"f{i}", lo=float(system.lo[i]), hi=float(system.hi[i])) for i in range(system.n)]
    return concl


def condition_c(system, fns, w1, w2=None, eps: float = 1e-6) -> Condition:
    prem = [Limit("W", lo=w1)] + ([] if w2 is None else [Limit("W", hi=w2)])
    return Condition(fns, system.lo, system.hi, prem, decrease(system, eps),
                     name="(c) w1 <= W_N <= w2 => W_N(f) - W_N <= -eps, g < 1, f in X")


S_NAME = "(s) W_N <= w2, V_P >= c2 => W_N(f) - W_N <= -eps, g < 1, f in X"


def condition_s(system, fns, c2, w2=None, eps: float = 1e-6) -> Condition:
    """The shell form's one condition. Its premise V_P >= c2 contains V_P > c2 (so verifying
    it proves (s)); it is compact, which is what eps = 0 (strict decrease) needs. With
    disturbances it is proved on X x Theta: the level's key W_N and the premise depend on x
    alone, so (s) then holds for every theta_k, and the shell form's proof reads the same."""
    prem = [Limit("V", lo=c2)] + ([] if w2 is None else [Limit("W", hi=w2)])
    return Condition(fns, *system.X_Theta, prem, decrease(system, eps), name=S_NAME)


def check_levels(system: System, mlp: MLP, P: np.ndarray, c2: float, w1: float | None, w2: float,
                 eps: float = 1e-6, budget: Budget = Budget(), progress: bool = False,
                 crown: bool | str = True, shell_from: float | None = None) -> dict:
    """Verify the certificate's conditions at the given levels: (a), (b), (c) of the
    Proposition ({"a": Result, "b": ..., "c": ...}), or (s) of the shell form when w1 is None.

    `shell_from` starts the shell of (c) at another level than w1 (to audit specifications
    that do so; the Proposition needs shell_from <= w1)."""
    conds = conditions(system, functions(system, mlp, P, crown), c2, w1, w2, eps, shell_from)
    return {k: verify(c, budget, progress=progress) for k, c in conds.items()}


def conditions(system: System, fns: dict, c2: float, w1: float | None, w2: float, eps: float = 1e-6,
               shell_from: float | None = None) -> dict:
    """The conditions at given levels: {"a": Condition, "b": ..., "c": ...} (Proposition), or
    {"s": Condition} (shell form) when w1 is None; with disturbances the shell form only
    (`paper_form_refused`)."""
    if w1 is None:
        if shell_from is not None:
            raise ValueError("shell_from is a level of condition (c); the shell form has no w1")
        return {"s": condition_s(system, fns, c2, w2, eps)}
    paper_form_refused(system)
    if not w1 < w2:
        raise ValueError(f"levels must satisfy w1 < w2, got w1 = {w1}, w2 = {w2}")
    return {"a": condition_a(system, fns, c2, w1), "b": condition_b(system, fns, c2, w2),
            "c": condition_c(system, fns, w1 if shell_from is None else shell_from, w2, eps)}


@dataclass
class NeuralLevels:
    """Levels found for (a), (b), (c) and how (`valid`: all three hold at c2, w1, w2)."""

    c2: float
    w1: float
    w2: float
    eps: float
    c2_b: float  # certified: every x in X with W_N(x) > w2 has V_P(x) > c2_b; (b) holds if c2 <= c2_b
    c1: float = 0.0
    searches: dict = field(default_factory=dict)  # name -> LevelResult of the last round
    rounds: list = field(default_factory=list)
    time_s: float = 0.0

    @property
    def valid(self) -> bool:
        return self.w1 < self.w2 and 0 < self.c2 <= self.c2_b

    def summary(self) -> dict:
        return {"c2": self.c2, "w1": self.w1, "w2": self.w2, "eps": self.eps, "c2_b": self.c2_b,
                "valid": self.valid, "rounds": self.rounds, "time_s": self.time_s,
                "searches": {k: v.summary() for k, v in self.searches.items()}}


def find_levels(system: System, mlp: MLP, P: np.ndarray, c2: float, c1: float = 0.0,
                eps: float = 1e-6, tol: float = 1e-3, method: str = "direct",
                budget: Budget = Budget(), progress: bool = False, crown: bool | str = True,
                max_rounds: int = 6, time_s: float | None = None) -> NeuralLevels:
    """The largest certified levels, by a fixed-point iteration of three level searches:

        w1   = sup{w : (a) holds at c2, w}     = inf{W_N(x) : V_P(x) > c2}
        w2   = sup{w : (c) holds at w1, w}     = inf{W_N(x) : W_N >= w1, (c) fails at x}
        c2_b = sup{c : (b) holds at c, w2}     = inf{V_P(x) : W_N(x) > w2}

    If c2 <= c2_b all three hold; otherwise c2 <- c2_b and repeat (c2, w1 and w2 only
    decrease, so this ends, usually in two rounds). Lowering c2 is sound: {V_P <= c} is a
    safe ROA for every 0 < c <= c2 (V_P decreases on {V_P <= c1} by the closed form and on
    c1 <= V_P <= c2 by the quadratic certificate). Levels of W_N are found to `tol`
    (absolute; W_N runs from 0 to about 1), c2_b to the relative `tol`.

    `method` "bisection" finds each level by the paper's bisection with restarts instead.
    `budget` applies to each search; after `time_s` seconds no new round starts (so the
    whole takes at most time_s plus one round, three searches of `budget`)."""
    _method(method)
    t0 = time.perf_counter()
    fns = functions(system, mlp, P, crown)
    top = _top(system, mlp)
    corners = np.array(np.meshgrid(*system.domain, indexing="ij")).reshape(system.n, -1).T
    cap_V = float(np.max(np.einsum("bi,ij,bj->b", corners, P, corners)))  # max of V_P on X (convex)

    def search(cond, fn, lo, hi, rel, ab):
        return _level(method, cond, fn, lo, hi, rel, ab, budget, progress)

    rounds, searches = [], {}
    for k in range(max_rounds):
        if k and time_s is not None and time.perf_counter() - t0 > time_s:
            c2 = rounds[-1]["c2"]  # out of time: the last round's levels, at its c2 (> c2_b: not valid)
            break
        la = search(condition_a(system, fns, c2), "W", 0.0, top, 0.0, tol)
        w1 = la.lower
        lc = search(condition_c(system, fns, w1, eps=eps), "W", w1, top, 0.0, tol)
        w2 = lc.lower
        b = Condition(fns, system.lo, system.hi, [], [Limit("W", hi=w2)], name="(b) as a level of V_P")
        lb = search(b, "V", 0.0, cap_V, tol, 0.0)
        searches = {"a": la, "c": lc, "b": lb}
        rounds.append({"c2": c2, "w1": w1, "w2": w2, "c2_b": lb.lower})
        if (c2 <= lb.lower and w2 > w1) or w2 <= w1 or lb.lower <= 0:
            break  # valid, or (c) fails just above w1 (a lower c2 keeps that point in the shell)
        c2 = lb.lower
    return NeuralLevels(c2, w1, w2, eps, lb.lower, c1, searches, rounds, time.perf_counter() - t0)


def _method(method):
    if method not in ("direct", "bisection"):
        raise ValueError(f"method must be 'direct' or 'bisection', got {method!r}")


def _top(system, mlp) -> float:
    return 1.0 + abs(mlp.point(np.zeros(system.n)))  # W_N is near 1 at the edge of the DOA


def _level(method, cond, fn, lo, hi, rel, ab, budget, progress):
    """The largest level of `fn` in [lo, hi] for `cond`: one direct search, or bisection."""
    if method == "direct":
        return level_search(cond, fn, cap=hi, rel_tol=rel, abs_tol=ab, budget=budget, progress=progress)
    return bisection(cond, fn, lo, hi, rel_tol=rel, abs_tol=ab, budget=budget, progress=progress)


@dataclass
class ShellLevel:
    """The shell form's level: (s) holds at c2 (the quadratic certificate's) and w2, so
    {x in X : W_N <= w2} ∪ {V_P <= c2} is a safe ROA. Any w2 the search certifies is sound,
    but one at or below W_N(0) (a search stopped by its budget far below the optimum) leaves
    the origin out of Omega and adds next to nothing to E: `valid` is then False, and the
    certificate is E alone (with the reason why)."""

    c2: float
    w2: float
    eps: float
    search: object  # LevelResult
    time_s: float = 0.0
    W0: float = 0.0  # W_N(0)
    w1 = None

    @property
    def valid(self) -> bool:
        return self.w2 > self.W0

    @property
    def searches(self) -> dict:
        return {"s": self.search}

    def summary(self) -> dict:
        return {"c2": self.c2, "w2": self.w2, "eps": self.eps, "valid": self.valid, "W0": self.W0, "time_s": self.time_s,
                "searches": {"s": self.search.summary()}}


def find_shell_level(system: System, mlp: MLP, P: np.ndarray, c2: float, eps: float = 1e-6,
                     tol: float = 1e-3, method: str = "direct", budget: Budget = Budget(),
                     progress: bool = False, crown: bool | str = True) -> ShellLevel:
    """w2 = inf{W_N(x) : x in X, V_P(x) >= c2, the conclusion of (s) fails at x}, certified
    from below to the absolute `tol`, by one level search (or the paper's bisection)."""
    _method(method)
    t0 = time.perf_counter()
    cond = condition_s(system, functions(system, mlp, P, crown), c2, eps=eps)
    r = _level(method, cond, "W", 0.0, _top(system, mlp), 0.0, tol, budget, progress)
    return ShellLevel(c2, r.lower, eps, r, time.perf_counter() - t0, mlp.point(np.zeros(system.n)))


def find(system: System, mlp: MLP, P: np.ndarray, c2: float, c1: float = 0.0, form: str = "shell",
         **options):
    """The levels of one form: `find_shell_level` ("shell") or `find_levels` ("paper")."""
    if form not in FORMS:
        raise ValueError(f"form must be one of {', '.join(FORMS)}, got {form!r}")
    if form == "paper":
        paper_form_refused(system)
    if form == "shell":
        options.pop("time_s", None), options.pop("max_rounds", None)
        return find_shell_level(system, mlp, P, c2, **options)
    return find_levels(system, mlp, P, c2, c1, **options)


def paper_form_refused(system: System) -> None:
    """A system with disturbances is certified in the shell form (s) alone: an error otherwise."""
    if system.disturbances:
        raise ValueError(f"system {system.name!r} has disturbances: its neural core is certified in the shell form "
                         "(s) only, on boxes of X x Theta")


FORMS = {
    "shell": "{x in X : W_N(x) <= w2} ∪ {V_P(x) <= c2}, by (s) (shell form, ours)",
    "paper": "{x in X : W_N(x) <= w2}, by (a), (b), (c) (Proposition, Section X-B); "
             "its union with {V_P(x) <= c2_quadratic} is a safe ROA too",
}


def conclusion_c(system: System, mlp: MLP, x) -> dict:
    """The parts of the conclusion of (c) at one point, in plain float64 (to say which part a
    counterexample breaks): W_N(x), the decrease W_N(f(x)) - W_N(x), g(x) (S is g < 1) and
    whether f(x) is in X."""
    x = np.asarray(x, dtype=np.float64)
    fx = system.evaluate_point(x)
    return {"x": x.tolist(), "W": mlp.point(x), "dW": mlp.point(fx) - mlp.point(x), "g": system.g_point(x),
            "f_in_X": bool(np.all((fx >= system.lo) & (fx <= system.hi)))}
