"""The whole pipeline of a certificate, stage after stage (`certify`):

1. the quadratic certificate {V_P <= c2} (Section X-A, `safedoa.certificates.quadratic`);
2. the neural levels of a form (`safedoa.certificates.certificate`: the shell form (s), or (a), (b), (c)
   of the Proposition, Section X-B) and their verification;
3. the Lyapunov core {L <= level} where the system has a candidate (`safedoa.certificates.lyapunov`);
4. the growth by verified backward reachability (`safedoa.certificates.grow`);
5. the areas on a grid, and the statement of what was proved (`safedoa.problem.statement`).

`certified` keeps a certificate file (`safedoa.certificates.certfile`) and reads it back while it was made
from the same model, options and code (`reusable`), as the book's chapters need. This module
is the top of the library's stages: the conditions and forms below it import none of it.
"""
from __future__ import annotations

import dataclasses
import inspect
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from ..base import kernels
from ..base.fileio import code_version
from ..check.reader import read_json, sha256
from ..enclosures.bounds import SymbolicFunction
from ..enclosures.network import MLP
from ..problem.schema import FORMAT, Certificate
from ..problem.statement import Statement
from ..problem.systems import System
from ..search.verify import VERIFIED, Budget
from .certfile import write_certificate
from .certificate import FORMS, S_NAME, ShellLevel, check_levels, find, paper_form_refused

# ---- the whole pipeline ----------------------------------------------------------------

def roa_areas(system: System, mlp: MLP | None, P: np.ndarray, c2: float, w2: float, grid: int, doa=None,
              cells=None, lyapunov=(None, -np.inf), progress: bool = False) -> dict:
    """Areas (volumes) on a grid over X of the neural ROA {W_N <= w2} (empty without a
    network, `mlp` None), the quadratic ROA {V_P <= c2}, their union (a certified safe ROA in
    both forms), the union with the grown cells (`cells`, a `grow.Cells`, when given) and the
    true safe DOA, and the share of the DOA each covers. A certified ROA lies inside the DOA;
    `*_outside_doa` counts grid points where it does not (0 unless the grid's simulation
    misclassifies a point). For a system with disturbances the reference is the outer
    estimate of its robust safe DOA (`robust.outer_grid`: what no adversary breaks), the
    shares lower bounds of the true ones ("reference" says so; "true_doa" is its area)."""
    from ..truth.values import ValueFunctions, grid_axes, grid_points, safe_doa_grid

    if doa is None and system.disturbances:
        from ..truth.robust import outer_grid

        doa = outer_grid(system, grid, P=P, progress=progress)
    elif doa is None:
        doa = safe_doa_grid(ValueFunctions(system), grid)
    if doa.system != system.name or doa.grid != grid:
        raise ValueError(f"the true safe DOA given is {doa.system}'s on a grid of {doa.grid}, not {system.name}'s on {grid}")
    x = grid_points(grid_axes(system, grid))
    with torch.no_grad():
        W = np.full(len(x), np.inf) if mlp is None else mlp(torch.from_numpy(x)).numpy()
    V = np.einsum("bi,ij,bj->b", x, P, x)
    inside = doa.inside.ravel()
    cell = doa.cell_volume
    neural, quad = W <= w2, V <= c2
    union = neural | quad
    L, level = lyapunov
    has_L = L is not None and np.isfinite(level)
    if has_L:
        with torch.no_grad():
            energy = SymbolicFunction(L, system.states)(torch.from_numpy(x)).numpy() <= level
        union = union | energy
    area = lambda m: float(m.sum()) * cell  # noqa: E731
    out = {"grid": grid, "true_doa": doa.area, "neural_roa": area(neural), "quadratic_roa": area(quad),
            "union_roa": area(union), "neural_coverage": area(neural & inside) / doa.area,
            "quadratic_coverage": area(quad & inside) / doa.area, "union_coverage": area(union & inside) / doa.area,
            "neural_outside_doa": int((neural & ~inside).sum()), "quadratic_outside_doa": int((quad & ~inside).sum())}
    if has_L:
        out |= {"lyapunov_roa": area(energy), "lyapunov_coverage": area(energy & inside) / doa.area}
    out["certified_roa"], out["certified_coverage"] = out["union_roa"], out["union_coverage"]
    if system.disturbances:
        out["reference"] = "outer estimate of the robust safe DOA (what no adversary breaks)"
    if cells is not None:
        grown = union | cells.contains(x)
        out |= {"grown_roa": area(grown), "grown_coverage": area(grown & inside) / doa.area,
                "grown_outside_doa": int((grown & ~inside).sum())}
        out["certified_roa"], out["certified_coverage"] = out["grown_roa"], out["grown_coverage"]
    return out


def _why_not(lv) -> str:
    """Why no neural levels were certified, in words."""
    if isinstance(lv, ShellLevel):
        s = lv.search
        stop = (f"stopped ({s.stop or 'its budget'}; {s.stats.total_s:.0f} s, {s.stats.boxes} boxes)" if s.budget_spent
                else "ended")
        return (f"the search for w2 (condition (s)) {stop} with w2 = {lv.w2:.6g} certified, not above "
                f"W_N(0) = {lv.W0:.6g} (best counterexample at W_N = {s.upper:.6g}); only the quadratic ROA "
                "is certified" + (" (a larger budget may help)" if s.budget_spent else ""))
    a = lv.searches.get("a")
    if a is not None and a.budget_spent and a.gap > 0.1 * max(abs(a.upper), 1e-3):
        return (f"the search for w1 (condition (a)) stopped at its budget ({a.stats.total_s:.0f} s, "
                f"{a.stats.boxes} boxes) with w1 = {a.lower:.6g} certified, far below the best counterexample "
                f"level {a.upper:.6g}; (c) then failed from that w1; only the quadratic ROA is certified "
                "(a larger budget may help)")
    c = lv.searches.get("c")
    if c is not None and c.budget_spent and c.lower <= lv.w1:
        return (f"the search for w2 stopped at its budget ({c.stats.total_s:.0f} s, {c.stats.boxes} boxes) before "
                f"certifying a level above w1 = {lv.w1:.6g} (best counterexample at W_N = {c.upper:.6g}); "
                "only the quadratic ROA is certified")
    if c is not None and c.counterexample is not None and c.lower <= lv.w1:
        return (f"condition (c) fails just above w1 = {lv.w1:.6g} (counterexample {c.counterexample} at "
                f"W_N = {c.upper:.6g}); only the quadratic ROA is certified")
    return f"(b) needs c2 <= {lv.c2_b:.6g}; no levels were found; only the quadratic ROA is certified"


def certify(system: System, mlp: MLP | None, model_file: str | None = None, eps: float = 1e-6,
            quad_eps: float = 1e-4, grid: int | None = None, budget: Budget | None = None,
            tol: float = 1e-3, progress: bool = False, quad_budget: Budget | None = None,
            levels_s: float | None = None, form: str = "shell", grow=None,
            quadratic=None, doa=None, record: dict | None = None,
            lyapunov: bool = True) -> tuple[Certificate, dict]:
    """Quadratic certificate, neural levels of `form` ("shell": (s), ours, the default, whose
    region contains the paper form's; "paper": (a), (b), (c) of the Proposition), their
    verification at the levels found, whose leaf boxes are returned for `check` (the shell
    form: the leaves of its level search, which prove (s) at the level it returns; the paper
    form, and a shell level found by bisection: a final verification at the levels), optionally
    the verified backward-reachable cells grown from the certified region (`grow`, a
    `safedoa.certificates.grow.Growth`), and the areas on a grid.
    `budget` (default `Budget.for_dimension(n)`: a box count and a stall rule by dimension)
    applies to each neural search, `quad_budget` (default `Budget.for_quadratic(n)`, with
    `budget`'s device, cluster and time limit) to the quadratic one; `levels_s` bounds the paper form's searches together (`find_levels`'
    time_s); a search stopped by its budget still returns a certified level (its lower
    bound), only further from the optimum than `tol`. `quadratic`: a quadratic certificate
    already computed for `system` (`quadratic.quadratic_certificate`), to certify several
    forms of one network without repeating it. `doa`: the true safe DOA on `grid`
    (`values.GridDOA`, e.g. `values.cached_safe_doa`), where it is simulated already.

    `lyapunov`: where the system has a Lyapunov candidate (`System.lyapunov`), certify its
    largest level in condition (L) (`safedoa.certificates.lyapunov`) and grow from that core too.

    `mlp` None: no network, so no neural core: the quadratic core (and L's) and the growth
    from it. A system with disturbances is certified for every theta: the quadratic stage,
    (L) and, with a network, (s) (the shell form only) on boxes of X x Theta, the growth with
    a fresh theta at every step. The network may be any: one trained on the robust Zubov
    equation (`learner.train` on the system), or one of the nominal system, proved robust or
    not by (s). Its areas are counted against the outer estimate of its robust safe DOA on a
    grid of `default_grid` points per axis. Theta a point is the nominal system at that point
    (`at_point`).

    The request (what the certificate records of these options) is built and validated
    before any work starts. `record`, a dict, receives what each stage has certified as it
    ends (the quadratic certificate, the levels), so that a caller can keep it when a later
    stage fails or is interrupted.

    Returns (the certificate, a JSON-ready dict of the schema `safedoa.problem.schema.Certificate`,
    leaf boxes {"a": (lo, hi, kind), ...}; with growth also "cells": (index, round, steps,
    splits))."""
    from .quadratic import quadratic_certificate, with_leaves

    t0 = time.perf_counter()
    system = at_point(system)
    if system.inputs:
        return certify_controlled(system, mlp, eps=eps, quad_eps=quad_eps, grid=grid, budget=budget, tol=tol,
                                  progress=progress, quad_budget=quad_budget, grow=grow, record=record)
    record = {} if record is None else record
    given = quadratic = quadratic_of(quadratic)
    grid = grid or default_grid(system)
    budget, quad_budget = budgets(system, budget, quad_budget)
    request = requested(system, form=form, eps=eps, quad_eps=quad_eps, grid=grid, budget=budget, tol=tol,
                       quad_budget=quad_budget, levels_s=levels_s, grow=grow, quadratic=given, lyapunov=lyapunov)
    if quadratic is None:
        quadratic = quadratic_certificate(system, eps=quad_eps, budget=quad_budget, progress=progress)
    q = with_leaves(system, quadratic, quad_budget, progress)  # the checker re-proves them
    record |= {"request": request, "P": q.P.tolist(), "c1": q.c1, "c2_quadratic": q.c2, "quadratic": q.summary()}
    t_q = time.perf_counter()
    if mlp is None:  # no network: the quadratic core (and L's) alone, grown
        cert = fields(system, q, form, eps) | {"conditions": {}, "verified": False,
                                                "reason": "no network: no neural core was certified"}
        record |= {"c2": q.c2, "w1": None, "w2": None}
        leaves, t_l = {"q": q.leaf_boxes}, time.perf_counter()
    else:
        lv = find(system, mlp, q.P, q.c2, q.c1, form=form, eps=eps, tol=tol, budget=budget, progress=progress,
                  time_s=levels_s)
        record |= {"c2": lv.c2, "w1": lv.w1, "w2": lv.w2, "levels": lv.summary()}
        t_l = time.perf_counter()
        cert, leaves = _neural(system, mlp, q, lv, form, model_file, eps, budget, progress)
    t_v = time.perf_counter()
    w2 = cert["w2"] if cert["verified"] else -np.inf
    L, level = system.lyapunov if lyapunov else None, -np.inf
    if L is not None:  # the user's Lyapunov candidate, its certified level a core too
        from .lyapunov import find_lyapunov_level

        top = float(SymbolicFunction(L, system.states).bounds(*(torch.from_numpy(b)[None] for b in (system.lo, system.hi)))[1])
        found = find_lyapunov_level(system, L, q.P, q.c2, top, eps=eps, progress=progress,
                                    budget=dataclasses.replace(budget, boxes=max(budget.boxes, LYAPUNOV_BOXES)))
        level = found.level
        cert["lyapunov"] = found.summary() | {"eps": eps}
        if found.result is not None and np.isfinite(level):
            leaves["L"] = found.result.leaf_boxes
        record |= {"lyapunov": cert["lyapunov"]}
    t_L = time.perf_counter()
    cells = None
    if grow is not None:
        from .grow import Core, grow_region

        core = Core(q.P, q.c2, mlp if cert["verified"] else None, w2, L, level)
        region = grow_region(system, core, grow, progress=progress, cluster=budget.cluster)
        cert["growth"] = region.summary()
        cells = region.cells
        leaves["cells"] = region.arrays()
    t_g = time.perf_counter()
    statement = Statement.of(system, alpha=mlp and mlp.metadata.get("alpha"), lyapunov=L is not None)
    cert["statement"], cert["statement_sha256"] = statement.to_json(), statement.digest
    cert["request"] = request
    cert["kernels"] = kernels.state()  # as made: the pin, and whether numpy was loaded before it
    cert["areas"] = roa_areas(system, mlp, q.P, q.c2, w2, grid, doa=doa, cells=cells, lyapunov=(L, level),
                              progress=progress)
    cert["times"] = {"quadratic_s": t_q - t0, "levels_s": t_l - t_q, "final_verify_s": t_v - t_l,
                     "lyapunov_s": t_L - t_v, "growth_s": t_g - t_L, "areas_s": time.perf_counter() - t_g,
                     "total_s": time.perf_counter() - t0}
    return cert, leaves


def certify_controlled(system: System, mlp: MLP | None = None, eps: float = 1e-6, quad_eps: float = 1e-4,
                       grid: int | None = None, budget: Budget | None = None, tol: float = 1e-3,
                       progress: bool = False, quad_budget: Budget | None = None, grow=None,
                       record: dict | None = None, per_axis: int = 5) -> tuple[Certificate, dict]:
    """The certificate of a system with inputs (`safedoa.certificates.control`; the book's
    chapter 11): the LQR feedback K of the linearisation, the quadratic certificate of the
    closed loop x+ = f(x, K x) with K x in U in its safe set (`certify` of
    `System.closed_loop(K)`, no network), then, with `grow`, cells that join under one of
    the `per_axis`^m candidate controls each (`grow.grow_region` with `controls`). Its
    statement is the controlled system's, its feedback K under "control"; its areas are
    shares of the reference estimate of the safe null-controllability region
    (`safedoa.truth.control.reference_region`, not a proof)."""
    from ..truth.control import reference_region
    from .control import candidates, lqr
    from .grow import Core, grow_region

    if mlp is not None:
        raise ValueError(f"system {system.name!r} has inputs: it is certified without a network (its core is the "
                         "quadratic certificate of the LQR closed loop)")
    t0 = time.perf_counter()
    K, _ = lqr(system)
    closed = system.closed_loop(K)
    grid = grid or default_grid(system)
    ref = reference_region(system, grid)
    request = requested(system, eps=eps, quad_eps=quad_eps, grid=grid, budget=budget, tol=tol,
                        quad_budget=quad_budget, grow=grow, lyapunov=False)
    cert, leaves = certify(closed, None, eps=eps, quad_eps=quad_eps, grid=grid, budget=budget, tol=tol,
                           progress=progress, quad_budget=quad_budget, record=record, lyapunov=False,
                           doa=dataclasses.replace(ref, system=closed.name))
    t_g, cells = time.perf_counter(), None
    if grow is not None:
        region = grow_region(system, Core(np.asarray(cert["P"]), cert["c2_quadratic"]), grow, progress=progress,
                             cluster=budget and budget.cluster, controls=candidates(system, per_axis))
        cert["growth"], leaves["cells"], cells = region.summary(), region.arrays(), region.cells
    statement = Statement.of(system, lyapunov=False)
    cert |= {"system": system.name, "statement": statement.to_json(), "statement_sha256": statement.digest,
             "control": {"K": K.tolist()}, "request": request,
             "areas": roa_areas(system, None, np.asarray(cert["P"]), cert["c2_quadratic"], -np.inf, grid, doa=ref,
                                cells=cells)
             | {"reference": "reference estimate of the safe null-controllability region (grid backward "
                             "reachability over a control grid: not a proof)"}}
    cert["times"] |= {"growth_s": time.perf_counter() - t_g, "total_s": time.perf_counter() - t0}
    return cert, leaves


def fields(system: System, q, form: str, eps: float, mlp: MLP | None = None, model_file=None, lv=None) -> Certificate:
    """The certificate's fields (`safedoa.problem.schema.Certificate`) of the quadratic
    certificate `q` and, with a network, of its levels `lv`; without one, its c2 is q's."""
    return {"format": FORMAT, "form": form, "region": FORMS[form], "system": system.name, "model_file": model_file,
            "network": None if mlp is None else {"hidden": list(mlp.hidden), "n": mlp.n},
            "P": q.P.tolist(), "c1": q.c1, "c2_quadratic": q.c2, "quadratic": q.summary(),
            "c2": q.c2 if lv is None else lv.c2, "w1": None if lv is None else lv.w1, "w2": None if lv is None else lv.w2,
            "c2_b": getattr(lv, "c2_b", None), "eps": eps, "levels": {} if lv is None else lv.summary()}


def _neural(system: System, mlp: MLP, q, lv, form: str, model_file, eps: float, budget: Budget, progress: bool):
    """The certificate's fields of the neural levels `lv` and their leaf boxes (with (q)'s)."""
    cert = fields(system, q, form, eps, mlp, model_file, lv)
    leaves = {"q": q.leaf_boxes}
    if lv.valid:
        # the shell form's search recorded leaves that prove (s) at the w2 it returns; the
        # paper form's levels come from rounds of three searches, verified together at the end
        found = lv.search.verification(S_NAME) if form == "shell" else None
        res = ({"s": found} if found is not None else
               check_levels(system, mlp, q.P, lv.c2, lv.w1, lv.w2, eps=eps, budget=budget, progress=progress))
        cert["conditions"] = {k: r.summary() for k, r in res.items()}
        leaves |= {k: r.leaf_boxes for k, r in res.items() if r.leaf_boxes is not None}
        cert["verified"] = all(r.status == VERIFIED for r in res.values())
    else:
        cert["conditions"] = {}
        cert["verified"] = False
        cert["reason"] = _why_not(lv)
    return cert, leaves


def at_point(system: System) -> System:
    """The system, or, where Theta is a point, the nominal system there (what is certified)."""
    if system.disturbances and np.array_equal(*system.Theta):
        return system.at(system.Theta[0])
    return system


def default_grid(system: System) -> int:
    """Points per axis of a certificate's areas: 401 in 2-D, 15 beyond; with disturbances,
    where every point is simulated under every adversary for 20000 steps, 101 and 11; with
    inputs, where the reference estimate of N is one held control per grid point and control,
    401, 101 in 3-D (pendulum_actuator's reference estimate on 41, 61, 81 and 101 points per
    axis: 10.63, 10.23, 10.04, 9.88; 6.5 s at 101) and 21 beyond."""
    if system.disturbances:
        return 101 if system.n <= 2 else 11
    if system.inputs:
        return 401 if system.n <= 2 else 101 if system.n == 3 else 21
    return 401 if system.n <= 2 else 15


LYAPUNOV_BOXES = 1_000_000  # at least this many boxes per fixed-level proof of (L): a count, never a clock

_CERTIFY_DEFAULTS = {k: p.default for k, p in inspect.signature(certify).parameters.items()
                     if p.default is not inspect.Parameter.empty}


def budgets(system: System, budget: Budget | None, quad_budget: Budget | None) -> tuple[Budget, Budget]:
    """`certify`'s budgets: of the neural level searches (default `Budget.for_dimension`) and
    of the quadratic search (default `Budget.for_quadratic`, on the neural budget's device and
    cluster, with its time limit)."""
    budget = budget or Budget.for_dimension(system.n)
    quad = quad_budget or Budget.for_quadratic(system.n, time_s=budget.time_s, device=budget.device,
                                               cluster=budget.cluster)
    return budget, quad


def certify_options(system: System, max_boxes: int | None = None, stall: int | None = None,
                    quad_max_boxes: int | None = None, time_budget: float | None = None, cells: int | None = None,
                    steps: int | None = None, split: int | None = None, order: int = 1, grow: bool = True,
                    device: str = "cpu", cluster=None) -> dict:
    """`certify`'s `budget`, `quad_budget` and `grow` for the options of `safedoa certify`
    (`--max-boxes`, `--stall`, `--quad-max-boxes`, `--time-budget`, `--cells`, `--steps`,
    `--split`, `--order`, `--no-grow`; None: the default of the system's dimension), as the
    command line passes them; `certify_command` writes the command."""
    from .grow import Growth

    changes = {k: v for k, v in (("stall", stall),) if v is not None}
    common = {"time_s": math.inf if time_budget is None else time_budget, "device": device, "cluster": cluster}
    budget = Budget.for_dimension(system.n, **common, **changes, **({} if max_boxes is None else {"boxes": max_boxes}))
    quad = Budget.for_quadratic(system.n, **common, **changes,
                                **({} if quad_max_boxes is None else {"boxes": quad_max_boxes}))
    return {"budget": budget, "quad_budget": quad,
            "grow": Growth(cells=cells, steps=steps, split=split, order=order) if grow else None}


def certify_command(system: str, width: int = 80, **options) -> str:
    """`safedoa certify SYSTEM --out CERT.json` with `options` (`certify_options`' names; None
    left out), over lines of at most `width` characters, as a shell command."""
    words = [f"safedoa certify {system} --out CERT.json"] + [
        f"--{k.replace('_', '-')}" + ("" if v is True else f" {v}") for k, v in options.items()
        if v is not None and v is not False]
    lines = [words[0]]
    for w in words[1:]:
        lines[-1:] = [lines[-1] + " " + w] if len(lines[-1]) + len(w) + 3 <= width else [lines[-1], "    " + w]
    return " \\\n".join(lines)


def quadratic_of(quadratic):
    """A `QuadraticCertificate` as given to `certify`: itself, or the one a certificate (its
    JSON dict) records."""
    from .quadratic import QuadraticCertificate

    return QuadraticCertificate.of(quadratic["quadratic"]) if isinstance(quadratic, dict) else quadratic


def requested(system: System, **options) -> dict:
    """What a certificate is asked for (beside its system and model), as JSON: `certify`'s
    options with its defaults, the quadratic certificate given (its levels) or how one is
    computed, the library's code version and the CPU kernels in force (`kernels.key`)."""
    o = _CERTIFY_DEFAULTS | options
    if o["form"] != "shell":
        paper_form_refused(system)
    o["budget"], o["quad_budget"] = budgets(system, o["budget"], o["quad_budget"])
    budget = lambda b: {"boxes": b.boxes, "stall": b.stall, "stall_tol": b.stall_tol, "time_s": b.time_s,  # noqa: E731
                        "batch": b.batch, "ascent": b.ascent, "rule": b.rule()}
    q, grow = quadratic_of(o["quadratic"]), o["grow"] and o["grow"].resolved(system)
    request = {"form": o["form"], "grid": o["grid"] or default_grid(system), "eps": o["eps"],
               "tol": o["tol"], "levels_s": o["levels_s"], "budget": budget(o["budget"]),
               "quadratic": ({"eps": o["quad_eps"], "budget": budget(o["quad_budget"])} if q is None
                             else {"given": {"c1": q.c1, "c2": q.c2, "P": np.asarray(q.P).tolist()}}),
               "grow": None if grow is None else dataclasses.asdict(grow) | {"shape": grow.shape and list(grow.shape)},
               "lyapunov": str(system.lyapunov) if o["lyapunov"] and system.lyapunov is not None else None,
               "code": code_version(), "kernels": kernels.key()}
    return json.loads(json.dumps(request))


def reusable(path, system: System, model_file, **options) -> dict | None:
    """The certificate at `path` if `certify` made it for `system` (its statement: the same
    f, g, L, dt and box) from this very model file (its sha256) with these options
    (`certify`'s keywords) and this version of the library, else None."""
    system = at_point(system)
    try:
        cert = read_json(path)
        recorded = Statement.of_json(cert["statement"])
    except (OSError, ValueError, KeyError):  # none there, unreadable or of an older format: compute it
        return None
    options = {k: v for k, v in options.items() if k not in ("progress", "doa")}  # not what is computed
    model = None if model_file is None else sha256(model_file)  # None: a certificate without a network
    same = (cert.get("request") == requested(system, **options) and cert.get("model_sha256") == model
            and recorded.box == tuple(system.domain) and recorded.mismatch(Statement.of(system, lyapunov=recorded.lyapunov is not None)) is None)
    return cert if same else None


def certified(out, system: System, mlp: MLP, model_file, **options) -> tuple[dict, Path]:
    """(certificate, its file): the one at `out` where it is `reusable` (made from this model
    file with these options by this code), else `certify(system, mlp, model_file, **options)`
    written to `out`. The book's chapters certify through it, so that a chapter executed again
    (nbval, a reader's rerun) reads what its first run computed, and a chapter certifying a
    network as another did uses that certificate. `quadratic` may be a certificate (its
    dict), whose quadratic part is then reused. `mlp` and `model_file` None: a certificate
    without a network."""
    cert = reusable(out, system, model_file, **options)
    if cert is not None:
        return cert, Path(out)
    options["quadratic"] = quadratic_of(options.get("quadratic"))
    cert, leaves = certify(system, mlp, model_file=model_file and str(Path(model_file).resolve()), **options)
    out = write_certificate(cert, leaves, out)
    return read_json(out), out  # as written: the files relative to it, as a rerun reads it
