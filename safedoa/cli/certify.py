"""`safedoa certify`: the whole pipeline, from a system (and a network, or none) to a
certificate file. Everything that can be refused is refused before any work starts; a stage
that fails or is interrupted keeps what was proved in OUT.partial.json."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from . import options as o
from .common import Stopped, emit, load, placement, with_lyapunov


def add_certify(p):
    o.add(p, o.SYSTEM)
    o.MODEL.add(p, help="model file (.npz); without it a network is trained (with disturbances on the robust "
                        "Zubov equation; any network given is proved by (s) for every theta)")
    p.add_argument("--no-network", action="store_true",
                   help="train none: certify the quadratic core (and the Lyapunov candidate's) and grow from it")
    o.add(p, o.PROFILE, o.SEED)
    o.OUT.add(p, help="certificate to write (CERT.json; leaves in CERT.leaves.npz)")
    o.add(p, o.EPS, *o.SYSTEM_CHANGES, o.TOL, o.FORM)
    p.add_argument("--no-grow", action="store_true", help="no verified backward reachability: certify the core only")
    o.add(p, o.CELLS_OPTION, o.QUAD_MAX_BOXES, o.STEPS)
    o.LYAPUNOV.add(p, help=o.LYAPUNOV.kwargs["help"] + ", whose certified sublevel set is a core of the growth")
    p.add_argument("--no-lyapunov", action="store_true",
                   help="leave the system's own Lyapunov candidate out: the quadratic and neural cores only")
    o.add(p, o.SPLIT_OPTION, o.ORDER)
    o.GRID.add(p, help="points per axis of the grid the areas and shares are counted on (default 401 in 2-D, 15 "
                       "beyond; with disturbances 101 and 11)")
    o.add_search(p)
    o.add(p, o.JSON)
    p.set_defaults(run=certify)


def certify(args) -> int:
    from ..base.fileio import atomic_write
    from ..certificates.certfile import write_certificate
    from ..certificates.pipeline import certify, certify_options, requested
    from ..enclosures.network import load_model
    from ..learning.learner import settings_for, train
    from ..problem.schema import FORMAT
    from ..problem.statement import Statement

    system = load(args)
    if args.lyapunov and args.no_lyapunov:
        raise ValueError("--lyapunov gives a Lyapunov candidate and --no-lyapunov drops it: use one of them")
    if args.lyapunov:
        system = with_lyapunov(system, args.lyapunov)
    if args.no_lyapunov:
        system = dataclasses.replace(system, lyapunov=None)
    out = Path(args.out)
    # everything that can be refused is refused before any work starts
    if out.is_dir() or (out.parent.exists() and not out.parent.is_dir()):
        raise ValueError(f"--out {out} is not a file path")
    device, cluster = placement(args)
    chosen = certify_options(system, max_boxes=args.max_boxes, stall=args.stall, quad_max_boxes=args.quad_max_boxes,
                             time_budget=args.time_budget, cells=args.cells, steps=args.steps, split=args.split,
                             order=args.order, grow=not args.no_grow, device=device, cluster=cluster)
    neural, quad, grow = chosen["budget"], chosen["quad_budget"], chosen["grow"]
    requested(system, form=args.form, eps=args.eps, tol=args.tol, grid=args.grid, **chosen)
    if args.model and args.no_network:
        raise ValueError("--model gives a network and --no-network certifies without one: use one of them")
    if system.inputs and args.model:
        raise ValueError(f"system {system.name!r} has inputs: it is certified without a network (the LQR closed "
                         "loop's quadratic core and cells under candidate controls): leave --model out")
    if args.no_network or system.inputs:  # with inputs no network is trained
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
                               grid=args.grid, budget=neural, quad_budget=quad, progress=not args.json,
                               form=args.form, grow=grow, record=record)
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
    summary = {k: cert.get(k) for k in ("system", "form", "c1", "c2", "c2_quadratic", "w1", "w2", "verified",
                                        "reason", "growth", "areas", "times", "lyapunov")}
    summary |= {"n": system.n, "network": mlp is not None, "out": str(out),
                "disturbances": [list(d) for d in system.disturbances], "inputs": [list(d) for d in system.inputs],
                "control": cert.get("control"),
                "budgets": {"quadratic": quad.rule(), "neural": neural.rule()},
                "searches": cert.get("levels", {}).get("searches", {})}
    emit(args, summary, robust_lines if system.disturbances else controlled_lines if system.inputs else lines)
    return 0 if cert["verified"] or "growth" in cert else 1


def controlled_lines(r: dict) -> list:
    """certify's text for a system with inputs: a safely null-controllable region and its feedback."""
    a, K = r["areas"], r["control"]["K"]
    U = " x ".join(f"{u} in [{lo:g}, {hi:g}]" for u, lo, hi in r["inputs"])
    out = [f"{r['system']}: a safely null-controllable region with its feedback, U = {U}",
           f"  core: u = K x, K = {[[round(k, 4) for k in row] for row in K]} (LQR), {{V_P <= {r['c2_quadratic']:.6g}}} "
           f"with K x in U: {100 * a['quadratic_coverage']:.1f}% of the reference estimate {a['true_doa']:.4g}",
           f"  budget: quadratic {r['budgets']['quadratic']}"]
    out.append("  " + (grown(r) + f", each cell under one of {len(r['growth']['controls'])} controls"
                       if r["growth"] else f"certified region {a['certified_roa']:.4g}")
               + f"; {r['times']['total_s']:.1f} s; wrote {r['out']}")
    out.append(f"  (the reference estimate of the safe null-controllability region: grid backward reachability over "
               f"a control grid, {a['grid']} points per axis, not a proof)")
    return out


def lyapunov_line(r: dict, reference: str) -> list:
    """The line on the Lyapunov core, where the certificate has one."""
    if not r.get("lyapunov"):
        return []
    ly, a = r["lyapunov"], r["areas"]
    return [f"  Lyapunov core {{L <= {ly['level']:.6g}}} ({ly['verifications']} proofs, {ly['boxes']} boxes)"
            + (f": {100 * a['lyapunov_coverage']:.1f}% of {reference}" if "lyapunov_coverage" in a else
               ": no level certified")]


def grown(r: dict) -> str:
    a = r["areas"]
    return (f"after growth {a['certified_roa']:.4g} ({100 * a['certified_coverage']:.1f}%, "
            f"{r['growth']['grown_cells']} grown cells)")


def lines(r: dict) -> list:
    """certify's text for a system without disturbances."""
    a = r["areas"]
    w1 = "" if r["w1"] is None else f", w1 = {r['w1']:.6g}"
    w2 = f"w2 = {r['w2']:.6g}" if r["network"] else "no network (--no-network)"
    out = [f"{r['system']}: {r['form']} form {'VERIFIED' if r['verified'] else 'not verified'}; "
           f"c1 = {r['c1']:.4g}, c2 = {r['c2']:.6g}{w1}, {w2}",
           f"  budgets: quadratic {r['budgets']['quadratic']}; each neural level search {r['budgets']['neural']}"
           + "".join(f"; ({k}) stopped: {v['stop']} ({v['boxes']} boxes, {v['time_s']:.0f} s)"
                     for k, v in r["searches"].items() if v.get("stop"))]
    out += lyapunov_line(r, "the safe DOA")
    out.append(f"  neural core {{W_N <= w2}} {a['neural_roa']:.4g} ({100 * a['neural_coverage']:.1f}% of the safe DOA "
               f"{a['true_doa']:.4g}), quadratic ROA {a['quadratic_roa']:.4g} ({100 * a['quadratic_coverage']:.1f}%), "
               + (grown(r) if r["growth"] else
                  f"certified region {a['certified_roa']:.4g} ({100 * a['certified_coverage']:.1f}%)")
               + f"; {r['times']['total_s']:.1f} s; wrote {r['out']}")
    if r["n"] >= 3:
        out.append(f"  (shares counted on a grid of {a['grid']} points per axis, coarse in {r['n']}-D; "
                   "safedoa.reports.montecarlo measures them with confidence intervals)")
    return out


def robust_lines(r: dict) -> list:
    """certify's text for a system with disturbances: a robust safe ROA."""
    a = r["areas"]
    theta = " x ".join(f"{t} in [{lo:g}, {hi:g}]" for t, lo, hi in r["disturbances"])
    out = [f"{r['system']}: a robust safe ROA, for every sequence theta_k in Theta = {theta}; "
           f"c1 = {r['c1']:.4g}, c2 = {r['c2_quadratic']:.6g} (one P for every theta)"]
    if not r["network"]:
        out.append(f"  no network (--no-network): no neural core; budget: quadratic {r['budgets']['quadratic']}")
    else:
        out.append(f"  neural core (s) for every theta {'VERIFIED' if r['verified'] else 'not verified'}: "
                   f"w2 = {r['w2']:.6g}" + (f" ({100 * a['neural_coverage']:.1f}% of the outer estimate)"
                                            if r["verified"] else f"; {r.get('reason') or ''}"))
        out.append(f"  budgets: quadratic {r['budgets']['quadratic']}; the neural level search {r['budgets']['neural']}")
    out += lyapunov_line(r, "the outer estimate")
    out.append(f"  quadratic ROA {a['quadratic_roa']:.4g} ({100 * a['quadratic_coverage']:.1f}% of the outer estimate "
               f"{a['true_doa']:.4g} of the robust safe DOA)" + (f", {grown(r)}" if r["growth"] else "")
               + f"; {r['times']['total_s']:.1f} s; wrote {r['out']}")
    out.append(f"  (the outer estimate: what no adversary of safedoa.truth.robust breaks, on a grid of {a['grid']} points "
               "per axis; the true shares are at least these)")
    return out
