"""dReal as a second verifier for the same `verify.Condition` objects (the paper's Table I).

dReal decides "exists x in the box: premise(x) and not conclusion(x)" delta-completely:
`unsat` is exact (the condition holds: `verified`); `delta-sat` returns a box where a
delta-weakening of the formula holds, which may or may not hold a counterexample. Points of
that box are re-checked by plain float64 evaluation (`Condition.violates`); since a genuine
counterexample often lies just beside the box (within 1e-4 to 1e-2 of it), `near_box` then
looks around it by gradient ascent on the violation, as the engine's falsifier does, from
boxes grown step by step. A confirmed point gives `falsified`, none gives `unknown`. The formula is built with the terms of
`safedoa.exports.export` (the same walker that writes the SMT2 files), so the two agree.

PyPI's `dreal` wheel needs IBEX's shared library libibex.so, which no registry here provides:
`available()` then says so and `verify_dreal` raises `DrealUnavailable` with that reason.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import time

import numpy as np
import torch

from ..search.verify import FALSIFIED, UNKNOWN, VERIFIED, Condition, Result, Stats
from .export import CMP, ScalarNetwork, function_term, holds, violations


class DrealUnavailable(RuntimeError):
    """`import dreal` does not work here."""


def available() -> tuple[bool, str]:
    """(True, version) where `import dreal` works, else (False, the reason)."""
    try:
        import dreal
    except Exception as exc:  # ImportError, or OSError for a missing libibex.so
        return False, (f"import dreal failed ({type(exc).__name__}: {exc}); PyPI's dreal wheel needs "
                       "IBEX's libibex.so, which neither PyPI nor Debian provides")
    return True, f"dreal {getattr(dreal, '__version__', '(version unknown)')}"


class DrealOps(ScalarNetwork):
    """`symbolic.evaluate` arithmetic on dReal expressions."""

    def __init__(self, dreal):
        self.d = dreal

    def const(self, value, like=None):
        return float(value)

    def add(self, a, b):
        return a + b

    def sum(self, terms):
        return sum(terms[1:], terms[0])

    def mul(self, a, b):
        return a * b

    def pow_int(self, a, k):
        return a**k

    def __getattr__(self, name):  # sqrt, sin, cos, tan, exp, log, tanh, atan, abs
        return getattr(self.d, name)


def formula(cond: Condition, dreal):
    """(variables, the counterexample formula of `cond` as a dReal Formula)."""
    x = [dreal.Variable(f"x{i}") for i in range(cond.lo.size)]
    ops = DrealOps(dreal)
    term = {name: function_term(cond.functions[name], x, ops) for name in cond.used()}
    parts = [v >= float(lo) for v, lo in zip(x, cond.lo)] + [v <= float(hi) for v, hi in zip(x, cond.hi)]
    parts += [CMP[op](term[lim.fn], c) for lim in cond.premise for op, c in holds(lim)]
    fails = [CMP[op](term[lim.fn], c) for lim in cond.conclusion for op, c in violations(lim)]
    parts.append(dreal.Or(*fails) if len(fails) > 1 else fails[0])
    return x, dreal.And(*parts)


def _solve(cond, delta, jobs, conn):
    import dreal

    x, f = formula(cond, dreal)
    config = dreal.Config()
    config.precision = delta
    config.number_of_jobs = jobs
    box = dreal.CheckSatisfiability(f, config)
    conn.send(None if box is None else [(box[v].lb(), box[v].ub()) for v in x])
    conn.close()


def verify_dreal(cond: Condition, delta: float = 1e-4, time_s: float = 600.0, jobs: int = 1) -> Result:
    """Verify `cond` with dReal at precision `delta` within `time_s` seconds (dReal runs in
    a child process, stopped at the budget: `unknown`)."""
    ok, why = available()
    if not ok:
        raise DrealUnavailable(why)
    if not delta > 0:
        raise ValueError(f"delta must be positive, got {delta}")
    t0 = time.perf_counter()
    recv, send = mp.Pipe(duplex=False)
    proc = mp.get_context("fork").Process(target=_solve, args=(cond, delta, jobs, send), daemon=True)
    proc.start()
    send.close()
    answer = "timeout"
    if recv.poll(time_s):
        try:
            answer = recv.recv()
        except EOFError:  # the child died without answering
            proc.join(1.0)
            raise RuntimeError(f"dReal stopped without an answer (exit code {proc.exitcode})") from None
    proc.join(1.0)
    if proc.is_alive():
        proc.kill()
    stats = Stats(total_s=time.perf_counter() - t0)
    name = f"{cond.name} [dReal, delta {delta:g}]"
    if answer == "timeout":
        return Result(UNKNOWN, name, reason=f"time budget spent ({time_s:g} s)", stats=stats)
    if answer is None:
        return Result(VERIFIED, name, reason=f"dReal: unsat at delta {delta:g}", stats=stats)
    p = near_box(cond, *np.array(answer, dtype=float).T)
    if p is not None:
        return Result(FALSIFIED, name, counterexample=p, values=cond.point_values(p), stats=stats)
    return Result(UNKNOWN, name, reason=f"dReal: delta-sat box {answer}, no point of it or near it re-checks "
                  "as a counterexample", stats=stats)


RADII = (0.0, 1e-4, 1e-3, 1e-2, 3e-2)  # how far around a delta-sat box `near_box` looks, per unit of X's sides


def near_box(cond: Condition, lo, hi, radii=RADII, starts: int = 64, steps: int = 30, seed: int = 0):
    """A counterexample of `cond` in or near the box [lo, hi] (a dReal delta-sat box), or None.

    For each radius r of `radii` in turn, the box grown by r times the sides of the
    condition's box (and clipped to it): its centre, random points and, from
    them, `steps` of projected gradient ascent on the violation (`verify.ascend`). Every
    candidate is re-checked by plain float64 evaluation; the first confirmed one is returned."""
    from ..search.verify import ascend

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    side = cond.hi - cond.lo
    gen = np.random.default_rng(seed)
    for r in radii:
        blo, bhi = np.maximum(lo - r * side, cond.lo), np.minimum(hi + r * side, cond.hi)
        if np.any(blo > bhi):
            continue
        x0 = np.vstack([(blo + bhi) / 2, gen.uniform(blo, bhi, (starts - 1, lo.size))])
        tlo, thi = (torch.from_numpy(np.broadcast_to(v, x0.shape).copy()) for v in (blo, bhi))
        x = ascend(cond, torch.from_numpy(x0), tlo, thi, steps)
        for p in np.vstack([x0, x.numpy()]):
            p = [float(v) for v in p]
            if all(math.isfinite(v) for v in p) and cond.violates(p):
                return p
    return None
