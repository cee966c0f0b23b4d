"""The proof obligations of a certificate's claim, written down, and the relations discharged.

A valid certificate's claim is "R is a (robust) safe ROA" with R the union of {V_P <= c2} of
Section X-A, {x in X : W_N(x) <= w2} of Section X-B (or of the shell form (s), ours),
{x in X : L(x) <= level} of a Lyapunov core and the grown cells. The proof of each part uses
relations between the recorded numbers as much as the leaves: (s) and (a)-(c) conclude
about the union with E = {V_P <= c2} only where E is the quadratic ROA that was proved, so the
neural c2 must not exceed the proved c2 of (q); a decrease margin eps is a margin only when it
is finite and positive (0 only where the premise is compact and the decrease strict); the
levels of the paper form must be ordered. `OBLIGATIONS` lists every obligation the claim
rests on, why, and what discharges it; `relations` discharges those that are relations
between the typed numbers of a `reader.Claim`, and the verdict (`verdict`) the others by
evidence (the statement's digest and the files' hashes in `reader`, the leaves in `leaves`,
the closed form of c1 in `quadratic`, the cells in `cells`). Anything the printed claim rests
on that no obligation covers is a defect of this list.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .reader import Claim


@dataclass(frozen=True)
class Obligation:
    """One obligation: its `key` (as `check` prints it), what must hold, why the claim needs
    it, and the evidence that discharges it."""

    key: str
    holds: str
    why: str
    evidence: str


OBLIGATIONS = (
    Obligation("statement", "the statement is rebuilt from its data, within limits, and matches its sha256 "
               "(and the system of --system, where given)", "the claim is about this f, g, X, Theta, L and nothing else",
               "the digest of the canonical statement (reader)"),
    Obligation("files", "the model and the leaves file are regular files inside the certificate's folder whose "
               "sha256 the certificate records", "the leaves and W_N re-proved are the ones certified",
               "sha256 of each file, its arrays measured from their headers (reader)"),
    Obligation("equilibrium", "f(0) = 0 (for every theta in Theta)", "every region converges to the origin",
               "own interval enclosure of f(0); with theta, sympy's identity f(0, theta) = 0"),
    Obligation("P", "P is symmetric positive definite", "V_P(x) = x^T P x is a Lyapunov candidate; its "
               "sublevel sets are ellipsoids", "exact elimination in rationals (no pivot <= 0)"),
    Obligation("quadratic levels", "c1 and c2 of (q) are finite, c1 > 0",
               "E = {V_P <= c2} is printed; c1 bounds the local closed form", "relation"),
    Obligation("quadratic margin", "eps of (q) is finite and > 0", "(q) is not strict: the decrease is by eps",
               "relation"),
    Obligation("disturbances", "the box Theta the quadratic certificate records is the statement's",
               "every condition quantifies over the statement's Theta", "relation"),
    Obligation("closed form", "B = [-R, R] lies in S, c1 <= a1 of Section X-A, {V_P <= c1} lies in B",
               "{V_P <= c1} is a safe ROA without leaves", "own bounds of g and of the Hessians of f on a grid of B"),
    Obligation("E in X", "{V_P <= c2} lies in X (c2 of (q))", "the leaves of (q) cover X only",
               "extent sqrt(c2 (P^-1)_ii) against X, in rationals"),
    Obligation("(q)", "c1 <= V_P <= c2 => V_P(f) - V_P <= -eps, g < 1, on X x Theta",
               "E is invariant, safe and attracted to {V_P <= c1}", "leaves partitioning X x Theta, each re-proved"),
    Obligation("form", "the neural form is paper or shell; with disturbances shell",
               "the conditions re-proved are those of the form printed", "relation"),
    Obligation("neural levels", "c2 and w2 finite, c2 <= c2 of (q); paper form: w1 finite, w1 < w2",
               "(s) and (a)-(c) use E = {V_P <= c2} as the proved quadratic ROA", "relation"),
    Obligation("neural margin", "eps of (s) or (c) is finite and >= 0 (0: strict decrease on a compact premise)",
               "W_N decreases along trajectories by a margin: they reach E in finitely many steps", "relation"),
    Obligation("(a), (b), (c) or (s)", "the form's conditions at the recorded levels, on X x Theta",
               "{x in X : W_N <= w2} joins E as a safe ROA", "leaves partitioning X x Theta, each re-proved"),
    Obligation("Lyapunov core", "the statement has L; the level is finite; eps finite and >= 0",
               "{x in X : L <= level} joins E as the shell form with L for W_N", "relation"),
    Obligation("(L)", "V_P >= c2 of (q), L <= level => L(f) - L <= -eps, g < 1, f in X",
               "the Lyapunov core is a safe ROA with E", "leaves partitioning X x Theta, each re-proved"),
    Obligation("growth grid", "shape: n counts >= 1, its finest grid within the limit; lo, hi the statement's X; "
               "horizon steps >= 1; split <= 8; order 1 or 2",
               "cells are cells of this grid over X, proved with these enclosures", "relation"),
    Obligation("cells", "every index inside its grid, rounds >= 0, steps in 1..horizon (0 in round 0), "
               "splits in range, no cell twice, no overlaps", "each cell is the box re-proved, joined once",
               "the cell arrays (cells)"),
    Obligation("cells re-proved", "a cell of round r: in S for its steps j, [f^j] in X and in the core or the "
               "cells of rounds < r", "the union is a safe ROA by induction on the rounds",
               "own enclosures of f^j (natural, mean-value, affine or second order), each cell re-proved"),
    Obligation("feedback", "with inputs: K is a finite m x n matrix; (q) and E are those of the closed loop "
               "x+ = f(x, K x) with the bound K x in U among its obstacles, derived here from the statement and K",
               "on E the feedback K x is admissible, and E is a safe ROA of the closed loop",
               "relation, and the closed loop's statement built by the checker"),
    Obligation("controls", "with inputs: every candidate control u_C lies in U; a grown cell records one "
               "candidate, held for its steps j <= the horizon", "kappa(x) = (u_C, j): admissible, held j steps "
               "(memoryless where the horizon is 1)", "relation, and the cell arrays (cells)"),
    Obligation("controlled cells re-proved", "a cell of round r with control u_C held j steps: in S, "
               "[f_u^i](B) in S and X for i < j, [f_u^j](B) in X and in E or the cells of rounds < r",
               "the region is safely null-controllable by kappa, by induction on the rounds",
               "own enclosures of f(., u_C)^j, each cell re-proved"),
)
KEYS = tuple(o.key for o in OBLIGATIONS)


def _finite(*values) -> bool:
    return all(v is not None and math.isfinite(v) for v in values)


def relations(claim: Claim, st) -> list[tuple[str, str | None, str]]:
    """[(obligation key, None where it holds or why it fails, what holds, with its numbers)]
    for the obligations that are relations between the claim's numbers (`OBLIGATIONS`:
    evidence "relation"), for the parts the certificate claims, in the order of
    `OBLIGATIONS`. `st`: its `statement.Statement`."""
    c1, cq, eq = claim.c1, claim.c2_quadratic, claim.quadratic_eps
    out = [("quadratic levels", None if _finite(c1, cq) and c1 > 0 else "not finite with c1 > 0",
            f"c1 = {c1:.6g} > 0, c2 = {cq:.6g}"),
           ("quadratic margin", None if _finite(eq) and eq > 0 else "not finite and > 0", f"eps = {eq:.3g} > 0")]
    theta = [[str(t), float(lo), float(hi)] for t, lo, hi in st.disturbances]
    out.append(("disturbances", None if claim.theta is None or claim.theta == theta
                else f"the quadratic certificate records Theta = {claim.theta!r}, the statement {theta!r}",
                "none" if not theta else f"Theta = {' x '.join(f'[{lo:g}, {hi:g}]' for _, lo, hi in theta)}, "
                + ("as the statement's" if claim.theta is not None else "the statement's")))
    if claim.verified:
        form_ok = claim.form in ("paper", "shell") and not (st.disturbances and claim.form != "shell")
        out.append(("form", None if form_ok else "the forms are paper and shell, and with disturbances the "
                    "neural core is proved in the shell form (s) only", f"{claim.form}"))
        c2, w1, w2, eps = claim.c2, claim.w1, claim.w2, claim.eps
        why = None
        if not (_finite(c2, w2) and c2 <= cq):
            why = f"c2 = {c2!r}, w2 = {w2!r}: not finite with c2 <= c2 of (q) = {cq!r}"
        elif claim.form == "paper" and not (_finite(w1) and w1 < w2):
            why = f"levels do not satisfy w1 < w2 (w1 = {w1!r}, w2 = {w2!r})"
        out += [("neural levels", why, f"c2 = {c2:.6g} <= c2 of (q), w2 = {w2:.6g}"
                 + (f", w1 = {w1:.6g} < w2" if claim.form == "paper" and w1 is not None else "")),
                ("neural margin", None if _finite(eps) and eps >= 0 else f"eps = {eps!r}: not finite and >= 0",
                 f"eps = {eps:.3g}" + (" > 0" if eps else " = 0: strict decrease on a compact premise"))]
    ly = claim.lyapunov
    if ly is not None:
        out.append(("Lyapunov core", None if st.lyapunov is not None and _finite(ly.level, ly.eps) and ly.eps >= 0
                    else f"level {ly.level!r}, eps {ly.eps!r}: not finite with eps >= 0, or the statement has no L",
                    f"level {ly.level:.6g}, eps = {ly.eps:.3g}"))
    if st.inputs:
        K = claim.K
        out.append(("feedback", None if K is not None and np.all(np.isfinite(K)) else "K is not finite",
                    f"K = {np.array2string(K, precision=4)}, u = K x on E, K x in U among the closed loop's obstacles"))
    g = claim.growth
    if st.inputs and g is not None:
        lo, hi = np.array([b[1] for b in st.inputs]), np.array([b[2] for b in st.inputs])
        C = g.controls
        ok = C is not None and np.all((C >= lo) & (C <= hi))
        out.append(("controls", None if ok else "a candidate control lies outside U",
                    f"{len(C)} candidates in U, each held for a cell's steps j <= {g.steps}"
                    + (": the feedback is memoryless" if g.steps == 1 else "")))
    if g is not None:
        same = np.array_equal(g.lo, st.lo) and np.array_equal(g.hi, st.hi)
        out.append(("growth grid", None if same else
                    f"the growth's box {g.lo.tolist()} .. {g.hi.tolist()} is not the statement's X",
                    f"{' x '.join(map(str, g.shape))} cells over X, split up to {g.split} times, horizons "
                    f"1..{g.steps}, order {g.order}"))
    return out
