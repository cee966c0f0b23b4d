"""The `safedoa` command line: one sub-command per stage of the pipeline.

Every command that takes a SYSTEM accepts a registered name (`safedoa systems` lists them)
or a user file `path/to/file.py:NAME` defining a `safedoa.System` under NAME.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import textwrap
import time
from pathlib import Path

from .defaults import CELLS, DEFAULT_BOXES, DEFAULT_STALL, QUAD_BOXES, SPLIT

# Each command imports the engine (torch, sympy, the verifier) when it runs, so that --help,
# `systems` and argument errors answer at once and `check` never imports torch
# (tests/test_startup.py holds that; benchmarks/startup.py measures it).


def load_system(spec):
    """`safedoa.systems.load_system`, imported by the first command that builds a system."""
    from .systems import load_system

    return load_system(spec)


def with_lyapunov(system, spec):
    """`safedoa.systems.with_lyapunov`, imported where a command takes --lyapunov."""
    from .systems import with_lyapunov

    return with_lyapunov(system, spec)


def _cmd_systems(args) -> int:
    from .catalog import CATALOG

    for entry in CATALOG.values():
        print(entry.line())
    return 0


def _cmd_doa(args) -> int:
    from .values import ValueFunctions, safe_doa_grid

    system = load_system(args.system)
    values = ValueFunctions(system, max_steps=args.max_steps)
    start = time.perf_counter()
    doa = safe_doa_grid(values, args.grid, progress=not args.json)
    result = doa.summary() | {"time_s": time.perf_counter() - start}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{system.name}: safe DOA area inside X = {result['area']:.4f} "
              f"({100 * result['fraction']:.2f}% of X, grid {args.grid}^{system.n}, "
              f"{result['time_s']:.1f} s)")
        for k, v in result["outcomes"].items():
            print(f"  {k}: {v}")
    return 0


def _cmd_quadratic(args) -> int:
    from .quadratic import quadratic_certificate

    system = load_system(args.system)
    cert = quadratic_certificate(system, method=args.method, eps=args.eps, rel_tol=args.rel_tol,
                                 budget=_budget(args), confirm=args.confirm,
                                 progress=not args.json)
    result = cert.summary()
    if args.json:
        print(json.dumps(result))
    else:
        P = cert.P
        print(f"{system.name}: P = {P.round(4).tolist()}")
        print(f"  c1 = {cert.c1:.4f} (B = [-R, R], R = {[round(r, 4) for r in cert.B_radius]})")
        print(f"  c2_max = {cert.c2_max:.4f}")
        print(f"  c2 = {cert.c2:.6f} {cert.status} ({cert.method}; optimum <= {cert.c2_upper:.6f}, "
              f"counterexample {cert.counterexample})")
        print(f"  {cert.leaves} leaf boxes, {cert.boxes} boxes, {cert.times['total_s']:.2f} s")
    return 0 if cert.status == "verified" else 1


def _budget(args, n: int | None = None, quadratic: bool = False):
    """The search budget of a command: --max-boxes per search (`quadratic`: --quad-max-boxes),
    and the stall rule --stall, by default those of a level search on an n-dimensional system
    (`Budget.for_dimension(n)`; `quadratic`: `Budget.for_quadratic(n)`; n None: `Budget()`'s,
    for fixed-level proofs), --time-budget
    seconds as a safety net (none by default), on --device
    (auto: CUDA if torch sees a CUDA device, else the CPU), split over a Dask cluster with
    --workers or --scheduler (kept in args.cluster, closed by `main`)."""
    from .verify import Budget

    count, stall = args.quad_max_boxes if quadratic else args.max_boxes, args.stall
    device = args.device
    if device == "auto":
        import torch

        device = "cuda" if torch.cuda.is_available() else "cpu"
    if args.workers is not None or args.scheduler:
        from .cluster import Cluster

        if getattr(args, "cluster", None) is None:
            args.cluster = Cluster.start(args.workers, args.scheduler, args.pieces)
    changes = {k: v for k, v in (("boxes", count), ("stall", stall)) if v is not None}
    make = Budget if n is None else functools.partial(Budget.for_quadratic if quadratic else Budget.for_dimension, n)
    return make(time_s=args.time_budget if args.time_budget is not None else float("inf"),
                                device=device, cluster=getattr(args, "cluster", None), **changes)


def _count(least: int = 1, kind=int):
    """An argparse type: a number (`kind`) of at least `least` (a count, or seconds with
    kind=float and least 0, where 0 itself is refused), so that a bad option is refused by
    the parser, before any import or work."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if not (v > least if kind is float else v >= least) or v != v:
            words = "positive" if least == 1 or kind is float else f"at least {least}"
            raise argparse.ArgumentTypeError(f"must be {words}, got {text}")
        return v
    return parse


def _search_options(sp, per: str = "per search"):
    """--max-boxes, --stall, --time-budget, --device and the cluster options of a command that
    searches."""
    by_n = ", ".join(f"{n}-D {DEFAULT_BOXES[n]}" for n in sorted(DEFAULT_BOXES) if n >= 2)
    sp.add_argument("--max-boxes", type=_count(), default=None,
                    help=f"boxes {per} (default by dimension: {by_n}): the count that bounds a search, so that "
                         "its result does not depend on the machine's speed")
    sp.add_argument("--stall", type=_count(0), default=None,
                    help="stop a level search once its certified lower bound rises by at most 1e-3 (relative) over "
                         f"this many boxes (default by dimension: {', '.join(f'{n}-D {k}' for n, k in DEFAULT_STALL.items())}, "
                         "none below; 0: no such rule)")
    sp.add_argument("--time-budget", type=_count(0, float), default=None,
                    help=f"seconds {per}, a safety net (default: none); a search it stops says so")
    sp.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                    help="where boxes are bounded (auto: CUDA when present)")
    sp.add_argument("--workers", type=_count(), help="split each search over a local Dask cluster of N workers")
    sp.add_argument("--scheduler", help="split each search over the Dask cluster at this address")
    sp.add_argument("--pieces", type=_count(), default=16,
                    help="pieces of the box, one task each, on a cluster (default 16; the box limit bounds each)")


def _box(system, spec):
    """--box lo1,hi1,lo2,hi2,...: the system with another verification box X."""
    if not spec:
        return system
    import dataclasses

    try:
        v = [float(t) for t in spec.split(",")]
    except ValueError:
        raise ValueError(f"--box expects numbers lo1,hi1,lo2,hi2,..., got {spec!r}") from None
    if len(v) != 2 * system.n:
        raise ValueError(f"--box needs {2 * system.n} numbers for {system.n} states, got {len(v)}")
    return dataclasses.replace(system, domain=[(v[2 * i], v[2 * i + 1]) for i in range(system.n)])


def _interval(spec: str):
    """--disturbance NAME=LO:HI (or NAME=V, the point V): (name, lo, hi), refused at once when
    malformed or empty."""
    name, eq, rng = spec.partition("=")
    parts = rng.split(":")
    try:
        lo, hi = (float(parts[0]), float(parts[-1])) if eq and name and len(parts) in (1, 2) else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi)):
        raise argparse.ArgumentTypeError(f"expected NAME=LO:HI with finite numbers, got {spec!r}")
    if lo > hi:
        raise argparse.ArgumentTypeError(f"{name}: the interval [{lo:g}, {hi:g}] is empty (LO > HI)")
    return name, lo, hi


def _load(args):
    """The command's system: SYSTEM, with --box and --disturbance applied. Where every
    disturbance is narrowed to a point, the system at that point (no disturbances left)."""
    system = _box(load_system(args.system), args.box)
    given = getattr(args, "disturbance", None)
    if given:
        system = system.with_disturbances({name: (lo, hi) for name, lo, hi in given})
        lo, hi = system.Theta
        if (lo == hi).all():
            return system.at(lo)
    return system


def _system_options(sp):
    """--box and --disturbance, read by `_load`."""
    sp.add_argument("--box", help="verification box lo1,hi1,lo2,hi2,... (default: the system's)")
    sp.add_argument("--disturbance", type=_interval, action="append", metavar="NAME=LO:HI",
                    help="narrow or widen a declared disturbance (NAME=V: the point V; every one a point: the "
                         "system at that point)")


def _network_and_P(system, path):
    """The network of a model file and P: the file's own P (the authors' files hold one)
    or the solution of the discrete Lyapunov equation."""
    import numpy as np

    from .network import load_model
    from .values import lyapunov_matrix

    mlp = load_model(path, system.n)
    with np.load(path, allow_pickle=False) as data:
        P = np.array(data["P"], dtype=float) if "P" in data.files else lyapunov_matrix(system.nominal().A)
    return mlp, P


def _cmd_train(args) -> int:
    from .learner import settings_for, train

    system = _load(args)  # with disturbances: the robust Zubov equation
    settings = settings_for(system, args.profile).parse(args.set)
    if args.device:
        settings = settings.replace(device=args.device)
    mlp = train(system, settings, seed=args.seed, out=args.out, resume=args.resume, progress=True)
    h = mlp.metadata["history"][-1]
    m = mlp.metadata
    print(f"{system.name}: alpha(x) = {m['alpha']:.6g} |x|^2 (mu = {m['mu']:.6g}, alpha_scale = {m['alpha_scale']:.6g}, "
          f"{'chosen from the data' if m['alpha_scale_auto'] else 'as set'})")
    print(f"{system.name}: wrote {args.out} ({'x'.join(map(str, mlp.hidden))} tanh, "
          f"{settings.epochs} epochs + {settings.refine_rounds} refinement rounds, {mlp.metadata['wall_time_s']:.1f} s; "
          f"last epoch loss {h['loss']:.3e}, residual {h['residual']:.3e}, data {h['data']:.3e})")
    if settings.refine_rounds:
        print("counterexamples of (c) the refinement rounds found (short of the decrease / unsafe): " + ", ".join(
            f"{e['counterexamples_decrease']}/{e['counterexamples_unsafe']}" for e in mlp.metadata["history"][settings.epochs:]))
    return 0


def _cmd_evaluate(args) -> int:
    from .learner import evaluate
    from .network import load_model

    system = _load(args)
    result = evaluate(system, load_model(args.model, system.n), grid=args.grid, progress=not args.json)
    if args.json:
        print(json.dumps(result))
    else:
        print(f"{system.name}: Zubov residual mean {result['residual_mean']:.3e}, max {result['residual_max']:.3e}; "
              f"data RMSE {result['data_rmse']:.3e}; best IoU {result['best_iou']:.4f} at level {result['best_level']:.3f}; "
              f"W_N(0) = {result['W0']:.3e}; alpha(x) = {result['alpha']:.6g} |x|^2")
        for lv, v in result["iou"].items():
            print(f"  IoU({{W_N < {lv}}}, true safe DOA) = {v:.4f}")
    return 0


def _conditions(args, system, mlp, P, crown: bool) -> dict:
    """The conditions that --c2, --w1, --w2, --eps (and --shell-from) state: (a), (b), (c) of
    the paper form or (s) of the shell form, with (L) of a Lyapunov core at --lyapunov-level
    (of --lyapunov, default the system's own candidate)."""
    from .certificate import conditions, functions

    conds = conditions(system, functions(system, mlp, P, crown), args.c2, _w1(args), args.w2, args.eps,
                       getattr(args, "shell_from", None))
    if args.lyapunov_level is not None:
        from .lyapunov import condition_L, lyapunov_functions

        if args.lyapunov:
            system = with_lyapunov(system, args.lyapunov)
        if system.lyapunov is None:
            raise ValueError(f"--lyapunov-level: {system.name} has no Lyapunov candidate; give one with --lyapunov")
        conds["L"] = condition_L(system, lyapunov_functions(system, system.lyapunov, P), args.c2,
                                 args.lyapunov_level, args.eps)
    return conds


def _cmd_verify(args) -> int:
    _w1(args)
    if args.condition is not None:  # refused in one line, before the engine is imported
        has = ["s"] if args.form == "shell" else ["a", "b", "c"]
        has += ["L"] if args.lyapunov_level is not None else []
        if args.condition not in has:
            raise ValueError(f"--condition {args.condition}: the {args.form} form has ({'), ('.join(has)})"
                             + ("" if "L" in has else "; (L) needs --lyapunov-level"))
    from .verify import verify

    startup = _startup_s()
    start = time.perf_counter()
    system = _load(args)
    mlp, P = _network_and_P(system, args.weights)
    conds = _conditions(args, system, mlp, P, crown=True)
    if args.condition is not None:
        conds = {args.condition: conds[args.condition]}
    setup = time.perf_counter()
    budget = _budget(args)
    res = {k: verify(c, budget, progress=not args.json) for k, c in conds.items()}
    out = {"system": system.name, "box": [list(b) for b in system.domain], "form": args.form, "c2": args.c2,
           "w1": args.w1, "w2": args.w2, "eps": args.eps, "lyapunov_level": args.lyapunov_level,
           "conditions": {k: r.summary() for k, r in res.items()}, "time_s": time.perf_counter() - start,
           "times": {"startup_s": startup, "setup_s": setup - start,
                     "bound_s": sum(r.stats.bound_s for r in res.values()),
                     "verify_s": sum(r.stats.total_s for r in res.values())}}
    if args.json:
        print(json.dumps(out))
    else:
        for k, r in res.items():
            extra = f" counterexample {r.counterexample} {r.values}" if r.counterexample else ""
            print(f"({k}) {r.status}: {r.leaves} leaves, {r.stats.total_s:.2f} s{extra}")
    return 0 if all(r.status == "verified" for r in res.values()) else 1


def _w1(args):
    """--w1 for the paper form; the shell form has none. Without --form, --w1 picks the
    paper form (so commands written before the shell form keep their meaning)."""
    if args.form is None:
        args.form = "paper" if args.w1 is not None else "shell"
    if args.form == "paper" and args.w1 is None:
        raise ValueError("--form paper needs --w1 (the shell form, the default, needs only --c2 and --w2)")
    if args.form == "shell" and args.w1 is not None:
        raise ValueError("--w1 is a level of the paper form: add --form paper, or leave --w1 out")
    return args.w1 if args.form == "paper" else None


def _cmd_levels(args) -> int:
    from .certificate import find, paper_form_refused
    from .quadratic import quadratic_certificate

    system = _load(args)
    if args.form == "paper":
        paper_form_refused(system)
    mlp, P = _network_and_P(system, args.weights)
    budget = _budget(args, system.n)
    start = time.perf_counter()
    c2, c1 = args.c2, 0.0
    if c2 is None:
        q = quadratic_certificate(system, budget=_budget(args))
        c2, c1, P = q.c2, q.c1, q.P
    lv = find(system, mlp, P, c2, c1, form=args.form, eps=args.eps, tol=args.tol, method=args.method,
              budget=budget, progress=not args.json)
    out = lv.summary() | {"system": system.name, "form": args.form, "c1": c1, "time_s": time.perf_counter() - start}
    if args.json:
        print(json.dumps(out))
    elif args.form == "shell":
        r = lv.search
        print(f"{system.name}: shell form, c2 = {lv.c2:.6g}, w2 = {lv.w2:.6g} (certified; "
              f"{'stopped by its budget, ' if r.budget_spent else ''}best counterexample at W_N = {r.upper:.6g}), "
              f"{out['time_s']:.1f} s")
    else:
        state = "certified" if lv.valid else "NOT certified"
        print(f"{system.name}: c2 = {lv.c2:.6g}, w1 = {lv.w1:.6g}, w2 = {lv.w2:.6g} ({state}; "
              f"(b) holds up to c2 = {lv.c2_b:.6g}), {out['time_s']:.1f} s")
    return 0 if lv.valid else 1


class Stopped(Exception):
    """A command that failed or was interrupted after doing work, having kept what it did."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def _cmd_certify(args) -> int:
    from .certfile import write_certificate
    from .check.reader import FORMAT
    from .fileio import atomic_write
    from .grow import Growth
    from .learner import settings_for, train
    from .network import load_model
    from .pipeline import certify, requested
    from .statement import Statement

    system = _load(args)
    if args.lyapunov and args.no_lyapunov:
        raise ValueError("--lyapunov gives a Lyapunov candidate and --no-lyapunov drops it: use one of them")
    if args.lyapunov:
        system = with_lyapunov(system, args.lyapunov)
    if args.no_lyapunov:
        import dataclasses

        system = dataclasses.replace(system, lyapunov=None)
    out = Path(args.out)
    # everything that can be refused is refused before any work starts
    if out.is_dir() or (out.parent.exists() and not out.parent.is_dir()):
        raise ValueError(f"--out {out} is not a file path")
    grow = None if args.no_grow else Growth(cells=args.cells, steps=args.steps, split=args.split, order=args.order)
    budget, quad_budget = _budget(args, system.n), _budget(args, system.n, quadratic=True)
    requested(system, form=args.form, eps=args.eps, tol=args.tol, budget=budget, quad_budget=quad_budget, grow=grow,
             grid=args.grid)
    if args.model and args.no_network:
        raise ValueError("--model gives a network and --no-network certifies without one: use one of them")
    if args.no_network:
        model, mlp = None, None
    elif args.model:
        model = Path(args.model)
        mlp = load_model(model, system.n)
    else:  # with disturbances, trained on the robust Zubov equation
        model = out.with_name(out.stem + ".model.npz")
        mlp = train(system, settings_for(system, args.profile), seed=args.seed, out=model)
    record, partial = {}, out.with_name(out.stem + ".partial.json")
    try:
        cert, leaves = certify(system, mlp, model_file=model and str(model.resolve()), eps=args.eps, tol=args.tol,
                               grid=args.grid,
                               budget=budget, quad_budget=quad_budget, progress=not args.json, form=args.form, grow=grow,
                               record=record)
        write_certificate(cert, leaves, out)
        partial.unlink(missing_ok=True)  # an earlier run's, now superseded
    except (Exception, KeyboardInterrupt) as exc:
        what = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"failed ({type(exc).__name__}: {exc})"
        kept = {"format": FORMAT, "partial": True, "verified": False, "system": system.name,
                "statement": Statement.of(system).to_json(), "model_file": model and str(model.resolve()),
                "error": what, **record}
        atomic_write(partial, lambda fh: fh.write(json.dumps(kept, indent=1, default=str).encode()))
        done = [k for k in ("quadratic", "levels") if k in record]
        kept = [f"the model {model}"] * bool(model) + [f"the {' and '.join(done)} in {partial}"] * bool(done)
        raise Stopped(f"certify {what}; " + (f"kept {' and '.join(kept)}" if kept else f"notes in {partial}"),
                      130 if isinstance(exc, KeyboardInterrupt) else 2) from None
    stop = cert.get("growth", {}).get("stop", "")
    if stop.startswith(("interrupted", "failed")):
        raise Stopped(f"certify: the growth {stop}; wrote {out} with them (a certified region, smaller than a "
                      "full run's)", 130 if stop.startswith("interrupted") else 2)
    a = cert["areas"]
    if args.json:
        print(json.dumps({k: cert.get(k) for k in ("system", "form", "c1", "c2", "w1", "w2", "verified", "growth",
                                                   "areas", "times")}))
    elif system.disturbances:
        theta = " x ".join(f"{t} in [{lo:g}, {hi:g}]" for t, lo, hi in system.disturbances)
        print(f"{system.name}: a robust safe ROA, for every sequence theta_k in Theta = {theta}; "
              f"c1 = {cert['c1']:.4g}, c2 = {cert['c2_quadratic']:.6g} (one P for every theta)")
        if mlp is None:
            print(f"  no network (--no-network): no neural core; budget: quadratic {quad_budget.rule()}")
        else:
            print(f"  neural core (s) for every theta {'VERIFIED' if cert['verified'] else 'not verified'}: "
                  f"w2 = {cert['w2']:.6g}" + (f" ({100 * a['neural_coverage']:.1f}% of the outer estimate)"
                                              if cert["verified"] else f"; {cert.get('reason', '')}"))
            print(f"  budgets: quadratic {quad_budget.rule()}; the neural level search {budget.rule()}")
        _print_lyapunov(cert, a, "the outer estimate")
        print(f"  quadratic ROA {a['quadratic_roa']:.4g} ({100 * a['quadratic_coverage']:.1f}% of the outer estimate "
              f"{a['true_doa']:.4g} of the robust safe DOA)"
              + (f", after growth {a['certified_roa']:.4g} ({100 * a['certified_coverage']:.1f}%, "
                 f"{cert['growth']['grown_cells']} grown cells)" if "growth" in cert else "")
              + f"; {cert['times']['total_s']:.1f} s; wrote {out}")
        print(f"  (the outer estimate: what no adversary of safedoa.robust breaks, on a grid of {a['grid']} points "
              "per axis; the true shares are at least these)")
    else:
        w1 = "" if cert["w1"] is None else f", w1 = {cert['w1']:.6g}"
        w2 = "no network (--no-network)" if mlp is None else f"w2 = {cert['w2']:.6g}"
        print(f"{system.name}: {cert['form']} form {'VERIFIED' if cert['verified'] else 'not verified'}; "
              f"c1 = {cert['c1']:.4g}, c2 = {cert['c2']:.6g}{w1}, {w2}")
        searches = cert["levels"].get("searches", {})
        print(f"  budgets: quadratic {quad_budget.rule()}; each neural level search {budget.rule()}"
              + "".join(f"; ({k}) stopped: {v['stop']} ({v['boxes']} boxes, {v['time_s']:.0f} s)"
                        for k, v in searches.items() if v.get("stop")))
        _print_lyapunov(cert, a, "the safe DOA")
        print(f"  neural core {{W_N <= w2}} {a['neural_roa']:.4g} ({100 * a['neural_coverage']:.1f}% of the safe DOA "
              f"{a['true_doa']:.4g}), quadratic ROA {a['quadratic_roa']:.4g} ({100 * a['quadratic_coverage']:.1f}%), "
              + (f"after growth {a['certified_roa']:.4g} ({100 * a['certified_coverage']:.1f}%, "
                 f"{cert['growth']['grown_cells']} grown cells)" if "growth" in cert else
                 f"certified region {a['certified_roa']:.4g} ({100 * a['certified_coverage']:.1f}%)")
              + f"; {cert['times']['total_s']:.1f} s; wrote {out}")
        if system.n >= 3:
            print(f"  (shares counted on a grid of {a['grid']} points per axis, coarse in {system.n}-D; "
                  f"safedoa.montecarlo measures them with confidence intervals)")
    return 0 if cert["verified"] or "growth" in cert else 1


def _print_lyapunov(cert: dict, a: dict, reference: str) -> None:
    """certify's line on the Lyapunov core, where it has one."""
    if "lyapunov" in cert:
        ly = cert["lyapunov"]
        print(f"  Lyapunov core {{L <= {ly['level']:.6g}}} ({ly['verifications']} proofs, {ly['boxes']} boxes)"
              + (f": {100 * a['lyapunov_coverage']:.1f}% of {reference}" if "lyapunov_coverage" in a else
                 ": no level certified"))


def _given(args):
    """The statement a reviewer ties a certificate to, by their own choice: the system of
    --system (its file is loaded) on the certificate's box, or the certificate's own
    statement, with the candidate of --lyapunov; None without either option."""
    import dataclasses

    from .check.reader import read_json
    from .statement import Statement

    if not (args.system or args.lyapunov):
        return None
    cert = read_json(args.certificate)
    recorded = cert.get("statement")
    if args.system:
        system = load_system(args.system)
        box = (recorded or {}).get("box", cert.get("box"))
        if box is not None:
            system = dataclasses.replace(system, domain=[tuple(b) for b in box])
    elif recorded is None:
        raise ValueError(f"{args.certificate} carries no statement: --lyapunov needs --system FILE:NAME beside it")
    else:
        system = Statement.of_json(recorded).system()
    if args.lyapunov:
        system = with_lyapunov(system, args.lyapunov)
    has_L = recorded["lyapunov"] is not None if recorded else "lyapunov" in cert
    return Statement.of(system, lyapunov=(has_L or bool(args.lyapunov)) and system.lyapunov is not None)


def _certificate_options(sp):
    """--system, --lyapunov and --model of a command that reads a certificate."""
    sp.add_argument("--system", metavar="FILE:NAME",
                    help="tie the certificate to this system (a registered name or a file, which is then "
                         "loaded: your choice): refused unless the certificate states the same f, g, L and dt; "
                         "a certificate without a statement is read as stating it")
    sp.add_argument("--lyapunov", metavar="FILE:NAME",
                    help="tie the certificate's Lyapunov candidate L to the one NAME in FILE defines")
    sp.add_argument("--model", metavar="PATH",
                    help="the model file, where it is not in the certificate's folder (default: as recorded)")


def _cmd_member(args) -> int:
    import numpy as np

    from .region import load_region

    region = load_region(args.certificate, model=args.model, given=_given(args))
    try:
        x = np.load(args.points)
    except (OSError, ValueError) as exc:
        raise ValueError(f"points file {args.points!r} could not be read ({exc})") from None
    inside, part = region.contains(x)
    if args.json:
        print(json.dumps({"certificate": args.certificate, "points": len(x), "inside": inside.tolist(),
                          "part": part}))
    else:
        for p, i, k in zip(x.tolist(), inside, part):
            print(f"{p}: {'inside (' + k + ')' if i else 'outside'}")
        print(f"{int(inside.sum())} of {len(x)} points in the certified region")
    return 0


CHECK_ALONE = 200_000  # leaves and cells a certificate's check re-proves in this process by default


def _check_cluster(args, evidence: dict):
    """Where `check` re-proves: the Dask cluster at --scheduler, a local one of --workers
    (1: this process), and by default a local one of 2 workers (at most the cores) once the
    certificate records more than CHECK_ALONE leaves and cells (`evidence`, its counts, read
    and bounded before any worker starts), else this process."""
    workers = args.workers
    if workers is None and not args.scheduler:
        from .threads import cores

        work = sum(evidence.get("leaves", {}).values()) + evidence.get("cells", 0)
        workers = min(2, len(cores())) if work > CHECK_ALONE else 1
    if workers == 1 and not args.scheduler:
        return None
    from .cluster import Cluster

    args.cluster = Cluster.start(workers, args.scheduler)
    return args.cluster


def _cmd_check(args) -> int:
    from .check import CertificateError, NotACertificate, check_certificate, printable, read_certificate

    startup, given = _startup_s(), _given(args)
    try:  # read and bounded whole (files, statement, evidence) before a worker starts
        cert = read_certificate(args.certificate, given, args.model)
        cluster = _check_cluster(args, cert.data.get("evidence") or {})
    except CertificateError as exc:
        if isinstance(exc, NotACertificate):
            raise
        cert = cluster = None  # INVALID: check_certificate says why
    report = check_certificate(args.certificate if cert is None else cert, depth=args.depth, budget=args.budget,
                               given=given, model=args.model, progress=not args.json, cluster=cluster)
    report["times"]["startup_s"] = startup
    report["workers"] = 1 if cluster is None else cluster.workers
    if args.json:
        print(json.dumps(report))
        return 0 if report["valid"] else 1
    lines = [f"{args.certificate}: {'VALID' if report['valid'] else 'INVALID'}"
             + (f" ({report['reason']})" if "reason" in report else "")
             + (f" (re-proved on {report['workers']} Dask workers)" if report["workers"] > 1 else "")]
    if "statement" in report:
        lines += ["  the statement, as the certificate records it:"] + [f"    {line}" for line in report["statement"]]
        lines.append(f"  its sha256: {report['statement_sha256']}")
        if report["valid"]:
            lines += textwrap.wrap(f"proved: {report['claim']}", 80, initial_indent="  ", subsequent_indent="    ")
    for k, r in report["conditions"].items():
        where = "proved by a search from X (no leaves recorded)" if r.get("searched") else f"{r['leaves']} leaves"
        lines.append(f"  ({k}) {'ok' if r['ok'] else 'FAILS'}: {where}" + (f"; {r['reason']}" if "reason" in r else ""))
    if "cells" in report:
        r = report["cells"]
        lines.append(f"  grown cells {'ok' if r['ok'] else 'FAIL'}: {r['cells']} cells"
                     + (f"; {r['reason']}" if "reason" in r else ""))
    if report.get("obligations"):
        lines.append("  obligations discharged:")
        lines += [w for o in report["obligations"]
                  for w in textwrap.wrap(f"{o['key']}: {o['by']}", 80, initial_indent="    ", subsequent_indent="      ")]
    for line in lines:
        print(printable(line))
    return 0 if report["valid"] else 1


def _cmd_plot(args) -> int:
    from .plots import certificate_figure

    fig = certificate_figure(args.certificate, grid=args.grid, model=args.model, given=_given(args))
    fig.savefig(args.out, dpi=150, bbox_inches="tight")
    print(f"wrote {args.out}")
    return 0


def _cmd_sweep(args) -> int:
    from .sweep import split_values, sweep

    grid = {}
    for name, values in args.p:
        if name in grid:
            raise ValueError(f"parameter {name} given twice")
        grid[name] = split_values(values)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    df = sweep(args.notebook, grid, args.out, args.profile, args.workers, args.scheduler)
    ok = int((df.status == "ok").sum())
    print(f"{ok} of {len(df)} runs ok; table: {args.out}/runs.csv, {args.out}/runs.html; figure: {args.out}/runs.png")
    for _, r in df[df.status != "ok"].iterrows():
        print(f"failed: {', '.join(f'{n}={r[n]}' for n, _ in args.p)}: {r.error}", file=sys.stderr)
    return 0 if ok == len(df) else 1


def _cmd_export(args) -> int:
    from .export import export

    formats = ("smt2", "vnnlib") if args.format == "all" else (args.format,)
    if args.quadratic:
        system, conds, what, levels = _quadratic_export(args)
    else:
        missing = [o for o, v in (("--weights", args.weights), ("--w2", args.w2)) if v is None]
        if missing or args.c1 is not None:
            raise ValueError("export: " + (f"{' and '.join(missing)} needed for the neural conditions "
                                           "(or --quadratic for (q))" if missing else "--c1 goes with --quadratic"))
        args.eps = 1e-6 if args.eps is None else args.eps
        system = _load(args)
        mlp, P = _network_and_P(system, args.weights)
        w1 = _w1(args)
        conds = _conditions(args, system, mlp, P, crown=False)
        levels = f"c2 = {args.c2!r}, " + (f"w1 = {w1!r}, " if w1 is not None else "") + (
            f"w2 = {args.w2!r}, eps = {args.eps!r}") + (
            f", shell of (c) from {args.shell_from!r}" if args.shell_from is not None else "")
        what = ("condition (s) (shell form)" if w1 is None else "conditions (a), (b), (c)") + (
            f" and (L) at L <= {args.lyapunov_level!r}" if "L" in conds else "")
    files = export(conds, args.out, formats, title=f"{system.name}: {what}",
                   system=system.name, model=args.weights or "none", levels=levels, dtype=args.dtype)
    for f in files:
        print(f)
    if args.dtype == "float32" and "vnnlib" in formats:
        from .export import float32_margins

        for k, m in float32_margins(conds).items():
            if not m["float32_error"] < m["margin"]:
                print(f"warning: {k}: the float32 rounding error of {m['function']} "
                      f"({m['float32_error']:.2g}, at {m['points']} sampled points) is not below the "
                      f"condition's smallest sampled margin ({m['margin']:.2g}); a float32 verdict proves "
                      "little there: export in float64 (the default)", file=sys.stderr)
    return 0


def _quadratic_export(args):
    """(system, conditions, what, levels) of `export --quadratic`: (q) at --c1 and --c2 for the
    system's P (the Lyapunov matrix of its linearisation, at Theta's centre with disturbances),
    on X x Theta with disturbances."""
    from .quadratic import quadratic_condition
    from .values import lyapunov_matrix
    from .verify import Limit

    given = [o for o, v in (("--weights", args.weights), ("--w1", args.w1), ("--w2", args.w2),
                            ("--lyapunov-level", args.lyapunov_level), ("--shell-from", args.shell_from)) if v is not None]
    if given or args.c1 is None:
        raise ValueError("export --quadratic: " + (f"{', '.join(given)} belong to the neural conditions"
                                                   if given else "--c1 is needed"))
    if not 0 < args.c1 <= args.c2:
        raise ValueError(f"export --quadratic: 0 < c1 <= c2 needed, got c1 = {args.c1!r}, c2 = {args.c2!r}")
    args.eps = 1e-4 if args.eps is None else args.eps
    system = _load(args)
    P = lyapunov_matrix(system.nominal().A)
    cond = quadratic_condition(system, P, args.c1, args.eps).with_premise(Limit("V", hi=args.c2))
    theta = " x ".join(f"{t} in [{lo:g}, {hi:g}]" for t, lo, hi in system.disturbances)
    what = "condition (q) of the quadratic certificate" + (f", for every theta: {theta}" if theta else "")
    return system, {"q": cond}, what, f"c1 = {args.c1!r}, c2 = {args.c2!r}, eps = {args.eps!r}"


FORM_HELP = ("certificate form: shell (default; ours: one condition (s), region {W_N <= w2} ∪ {V_P <= c2}) "
             "or paper (the Proposition's (a), (b), (c))")


THREADS_HELP = ("torch threads: N, or auto (default, or SAFEDOA_THREADS): one per core free when the "
                "command starts, so that a busy core does not stall every parallel operation")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="safedoa", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"safedoa {__version__}")
    p.add_argument("--threads", default=None, help=THREADS_HELP)
    sub = p.add_subparsers(dest="command", required=True)

    sp = sub.add_parser("systems", help="list the registered systems")
    sp.set_defaults(run=_cmd_systems)

    sp = sub.add_parser("doa", help="ground-truth safe DOA on a grid over X, by simulation")
    sp.add_argument("system", help="registered name or path/to/file.py:NAME")
    sp.add_argument("--grid", type=int, default=201, help="grid points per axis (default 201)")
    sp.add_argument("--max-steps", type=int, default=20000, help="simulation steps before 'undecided'")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(run=_cmd_doa)

    sp = sub.add_parser("quadratic", help="the quadratic certificate: P, c1, c2_max, certified c2")
    sp.add_argument("system", help="registered name or path/to/file.py:NAME")
    sp.add_argument("--method", choices=["direct", "bisection"], default="direct",
                    help="direct level search (default) or the paper's bisection with restarts")
    sp.add_argument("--eps", type=float, default=1e-4, help="V_P(f(x)) - V_P(x) <= -eps (default 1e-4)")
    sp.add_argument("--rel-tol", type=float, default=1e-3, help="relative gap at which the search stops")
    _search_options(sp, "per search")
    sp.add_argument("--confirm", action="store_true", help="verify again from scratch at the found c2")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(run=_cmd_quadratic)

    sp = sub.add_parser("train", help="train W_N on Zubov's equation (Section IX; with disturbances the "
                                      "robust one)")
    sp.add_argument("system", help="registered name or path/to/file.py:NAME")
    sp.add_argument("--profile", choices=["quick", "paper"], default="quick")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--out", required=True, help="model file to write (.npz)")
    sp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a setting by name (repeatable), e.g. --set epochs=5 --set hidden=20,20")
    sp.add_argument("--device", choices=["cpu", "cuda"], help="default: the profile's (cpu)")
    sp.add_argument("--resume", action="store_true", help="continue from OUT.ckpt")
    _system_options(sp)
    sp.set_defaults(run=_cmd_train)

    sp = sub.add_parser("evaluate", help="residual, data error and IoU with the true safe DOA")
    sp.add_argument("system", help="registered name or path/to/file.py:NAME")
    sp.add_argument("--model", required=True)
    sp.add_argument("--grid", type=int, default=201)
    _system_options(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(run=_cmd_evaluate)

    for name, fn, text in (("verify", _cmd_verify, "check conditions (a), (b), (c) at given levels"),
                           ("levels", _cmd_levels, "the largest certified levels c2, w1, w2")):
        sp = sub.add_parser(name, help=text)
        sp.add_argument("system", help="registered name or path/to/file.py:NAME")
        sp.add_argument("--weights", required=True, help="model file (.npz; its P is used if it has one)")
        sp.add_argument("--form", choices=["shell", "paper"], default=None if name == "verify" else "shell",
                        help=FORM_HELP + ("; default: paper with --w1, else shell" if name == "verify" else ""))
        if name == "verify":
            sp.add_argument("--c2", type=float, required=True)
            sp.add_argument("--w1", type=float, help="the paper form's inner level (--form paper only)")
            sp.add_argument("--w2", type=float, required=True)
        else:
            sp.add_argument("--c2", type=float, help="default: the certified quadratic c2")
            sp.add_argument("--method", choices=["direct", "bisection"], default="direct")
            sp.add_argument("--tol", type=float, default=1e-3, help="accuracy of the levels of W_N (default 1e-3)")
        sp.add_argument("--eps", type=float, default=1e-6, help="(c): W_N(f(x)) - W_N(x) <= -eps (default 1e-6)")
        _system_options(sp)
        if name == "verify":
            sp.add_argument("--condition", choices=["a", "b", "c", "s", "L"],
                            help="check this one condition of the form (default: all of them), as a verifier "
                                 "checks one property file")
            sp.add_argument("--lyapunov-level", type=float, help="also condition (L) of a Lyapunov core at this level")
            sp.add_argument("--lyapunov", metavar="FILE:NAME",
                            help="the Lyapunov candidate of (L) (default: the system's)")
        _search_options(sp, "per search" if name == "levels" else "per condition")
        sp.add_argument("--json", action="store_true")
        sp.set_defaults(run=fn)

    sp = sub.add_parser("sweep", help="papermill runs of a notebook over a grid of parameters, on Dask workers")
    sp.add_argument("notebook", help="a notebook (notebooks/NAME.md or .ipynb)")
    sp.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "V1,V2,..."),
                    help="a parameter and its values (repeatable; the runs are every combination)")
    sp.add_argument("--profile", choices=["quick", "paper"], default="quick")
    sp.add_argument("--out", required=True, help="folder of the runs and the table (reruns skip finished runs)")
    sp.add_argument("--workers", type=int, help="local Dask workers (default 2, at most the cores)")
    sp.add_argument("--scheduler", help="address of an existing Dask scheduler (instead of a local cluster)")
    sp.set_defaults(run=_cmd_sweep)

    sp = sub.add_parser("export", help="conditions (a), (b), (c), (s) or the quadratic (q) as SMT2 (dReal) and "
                                       "VNN-LIB + ONNX (alpha-beta-CROWN)")
    sp.add_argument("system", help="registered name or path/to/file.py:NAME")
    sp.add_argument("--weights", help="model file (.npz; its P is used if it has one); not with --quadratic")
    sp.add_argument("--quadratic", action="store_true",
                    help="export condition (q) of the quadratic certificate at --c1 and --c2: c1 <= V_P <= c2 => "
                         "V_P(f) - V_P <= -eps, g < 1 (no network; with disturbances, theta are inputs after x, "
                         "with their bounds: the condition holds for every theta)")
    sp.add_argument("--c1", type=float, help="(q)'s inner level (--quadratic)")
    sp.add_argument("--form", choices=["shell", "paper"], default=None,
                    help=FORM_HELP + "; default: paper with --w1, else shell")
    sp.add_argument("--c2", type=float, required=True)
    sp.add_argument("--w1", type=float, help="the paper form's inner level (--form paper only)")
    sp.add_argument("--w2", type=float, help="the neural level (needed without --quadratic)")
    sp.add_argument("--eps", type=float, help="(c), (s): W_N(f(x)) - W_N(x) <= -eps (default 1e-6; 0: strict < 0); "
                                              "(q): V_P(f(x)) - V_P(x) <= -eps (default 1e-4, the certificates')")
    sp.add_argument("--shell-from", type=float, help="start the shell of (c) at this level instead of w1")
    sp.add_argument("--lyapunov-level", type=float, help="also condition (L) of a Lyapunov core at this level")
    sp.add_argument("--lyapunov", metavar="FILE:NAME", help="the Lyapunov candidate of (L) (default: the system's)")
    sp.add_argument("--format", choices=["smt2", "vnnlib", "all"], default="all")
    sp.add_argument("--dtype", choices=["float32", "float64"], default="float64",
                    help="of the ONNX model (float32 warns where its rounding reaches the margins)")
    _system_options(sp)
    sp.add_argument("--out", required=True, help="folder to write (created if missing)")
    sp.set_defaults(run=_cmd_export)

    sp = sub.add_parser("certify", help="the whole pipeline: train (or load), quadratic, neural levels, growth, "
                                        "JSON (with disturbances: every stage for every theta)")
    sp.add_argument("system", help="registered name or path/to/file.py:NAME")
    sp.add_argument("--model", help="model file (.npz); without it a network is trained (with disturbances on the "
                                    "robust Zubov equation; any network given is proved by (s) for every theta)")
    sp.add_argument("--no-network", action="store_true",
                    help="train none: certify the quadratic core (and the Lyapunov candidate's) and grow from it")
    sp.add_argument("--profile", choices=["quick", "paper"], default="quick", help="training profile")
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--out", required=True, help="certificate to write (CERT.json; leaves in CERT.leaves.npz)")
    sp.add_argument("--eps", type=float, default=1e-6)
    _system_options(sp)
    sp.add_argument("--tol", type=float, default=1e-3, help="accuracy of the levels of W_N (default 1e-3)")
    sp.add_argument("--form", choices=["shell", "paper"], default="shell", help=FORM_HELP)
    sp.add_argument("--no-grow", action="store_true",
                    help="no verified backward reachability: certify the core region only")
    sp.add_argument("--cells", type=_count(), help="grid cells of the growth, in all (default by dimension: "
                                              + ", ".join(f"{n}-D {k}" for n, k in CELLS.items()) + ")")
    sp.add_argument("--quad-max-boxes", type=_count(), default=None,
                    help="boxes of the quadratic certificate's search (default by dimension: "
                         + ", ".join(f"{n}-D {QUAD_BOXES[n]}" for n in sorted(QUAD_BOXES) if n >= 2)
                         + "; --max-boxes is the neural levels')")
    sp.add_argument("--steps", type=_count(), help="most steps a grown cell may take to reach the region (default max(8, ceil(1.2 / dt)))")
    sp.add_argument("--lyapunov", metavar="FILE:NAME",
                    help="a Lyapunov candidate L (a sympy expression in the states, defined as NAME in FILE) "
                         "whose certified sublevel set is a core of the growth (default: the system's own, if any)")
    sp.add_argument("--no-lyapunov", action="store_true",
                    help="leave the system's own Lyapunov candidate out: the quadratic and neural cores only")
    sp.add_argument("--split", type=_count(0), help="times the border cells that did not join are split in 2^n children "
                                                  "and grown again (default by dimension: "
                                                  + ", ".join(f"{n}-D {k}" for n, k in SPLIT.items()) + ")")
    sp.add_argument("--order", type=int, choices=(1, 2), default=1,
                    help="Taylor order of the growth's affine form: 2 carries its quadratic terms from step to "
                         "step (tighter, slower; default 1)")
    sp.add_argument("--grid", type=_count(2), help="points per axis of the grid the areas and shares are counted on "
                                                 "(default 401 in 2-D, 15 beyond; with disturbances 101 and 11)")
    _search_options(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(run=_cmd_certify)

    sp = sub.add_parser("member", help="which points lie in a certificate's certified region")
    sp.add_argument("certificate")
    sp.add_argument("points", help="POINTS.npy: an array of shape (k, n)")
    _certificate_options(sp)
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(run=_cmd_member)

    sp = sub.add_parser("check", help="re-validate a certificate independently of the branch and bound; "
                                      "it reads the certificate's statement, its leaves and model, and runs no code")
    sp.add_argument("certificate")
    _certificate_options(sp)
    sp.add_argument("--depth", type=_count(0), default=16, help="bisections allowed per leaf or cell, one coordinate at a time (default 16)")
    sp.add_argument("--budget", type=_count(), default=2048, help="sub-boxes allowed per leaf or cell (default 2048)")
    sp.add_argument("--workers", type=_count(), default=None,
                    help="re-prove on a local Dask cluster of N workers (1: in this process; default: 2, at most the "
                         f"cores, for a certificate of more than {CHECK_ALONE} leaves and cells, else 1); the verdict "
                         "is the same")
    sp.add_argument("--scheduler", help="re-prove on the Dask cluster at this address")
    sp.add_argument("--json", action="store_true")
    sp.set_defaults(run=_cmd_check)

    sp = sub.add_parser("plot", help="the paper-style figure of a certificate")
    sp.add_argument("certificate")
    sp.add_argument("--out", required=True, help="FIG.png or FIG.pdf")
    sp.add_argument("--grid", type=int, default=301, help="points per axis of the figure's grid")
    _certificate_options(sp)
    sp.set_defaults(run=_cmd_plot)
    for sp in sub.choices.values():  # --threads after the command too
        sp.add_argument("--threads", default=argparse.SUPPRESS, help=THREADS_HELP)
    return p


def _startup_s() -> float | None:
    """Seconds from this process's start to now (a command calls it once it has imported what
    it needs: the interpreter, the imports, the parsing of the command line, torch's threads
    where it uses torch). Linux, from /proc at its 10 ms resolution; None elsewhere."""
    import os

    try:
        with open("/proc/self/stat") as fh:
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])  # field 22, starttime
        with open("/proc/uptime") as fh:
            up = float(fh.read().split()[0])
        return round(max(0.0, up - ticks / os.sysconf("SC_CLK_TCK")), 3)
    except (OSError, ValueError, IndexError):
        return None


NO_TORCH = ("systems", "check")  # commands that never import torch: their --threads is checked, not applied


def main(argv: list[str] | None = None) -> int:
    from .threads import threads, use

    args = build_parser().parse_args(argv)
    try:
        threads(args.threads, measure=False) if args.command in NO_TORCH else use(args.threads)
        return args.run(args)
    except (ValueError, FileNotFoundError) as exc:  # InvalidSystem, VerificationError, ModelFileError, ...
        from .check.reader import printable

        print(printable(f"safedoa {args.command}: error: {exc}"), file=sys.stderr)
        return 2
    except Stopped as exc:
        print(f"safedoa {args.command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"safedoa {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if getattr(args, "cluster", None) is not None:
            args.cluster.close()
