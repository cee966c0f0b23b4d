"""The commands on the conditions of a network: `verify` (at given levels), `levels` (the
largest certified ones) and `export` (to dReal's SMT2 and VNN-LIB + ONNX)."""
from __future__ import annotations

import sys
import time

from . import options as o
from .common import budget, conditions, emit, form_and_w1, load, network_and_P, startup_s

FORM_BY_W1 = o.FORM.kwargs["help"] + "; default: paper with --w1, else shell"


def add_verify(p):
    o.add(p, o.SYSTEM)
    o.WEIGHTS.add(p, required=True)
    o.FORM.add(p, default=None, help=FORM_BY_W1)
    o.C2.add(p, required=True)
    o.add(p, o.W1)
    o.W2.add(p, required=True)
    o.add(p, o.EPS, *o.SYSTEM_CHANGES)
    p.add_argument("--condition", choices=["a", "b", "c", "s", "L"],
                   help="check this one condition of the form (default: all of them), as a verifier checks one "
                        "property file")
    o.add(p, o.LYAPUNOV_LEVEL)
    o.LYAPUNOV.add(p, help="the Lyapunov candidate of (L) (default: the system's)")
    o.add_search(p, "per condition")
    o.add(p, o.JSON)
    p.set_defaults(run=verify)


def verify(args) -> int:
    form_and_w1(args)
    if args.condition is not None:  # refused in one line, before the engine is imported
        has = ["s"] if args.form == "shell" else ["a", "b", "c"]
        has += ["L"] if args.lyapunov_level is not None else []
        if args.condition not in has:
            raise ValueError(f"--condition {args.condition}: the {args.form} form has ({'), ('.join(has)})"
                             + ("" if "L" in has else "; (L) needs --lyapunov-level"))
    from ..search.verify import verify

    startup = startup_s()
    start = time.perf_counter()
    system = load(args)
    mlp, P = network_and_P(system, args.weights)
    conds = conditions(args, system, mlp, P, crown=True)
    if args.condition is not None:
        conds = {args.condition: conds[args.condition]}
    setup = time.perf_counter()
    b = budget(args)
    res = {k: verify(c, b, progress=not args.json) for k, c in conds.items()}
    out = {"system": system.name, "box": [list(x) for x in system.domain], "form": args.form, "c2": args.c2,
           "w1": args.w1, "w2": args.w2, "eps": args.eps, "lyapunov_level": args.lyapunov_level,
           "conditions": {k: r.summary() for k, r in res.items()}, "time_s": time.perf_counter() - start,
           "times": {"startup_s": startup, "setup_s": setup - start,
                     "bound_s": sum(r.stats.bound_s for r in res.values()),
                     "verify_s": sum(r.stats.total_s for r in res.values())}}
    emit(args, out, lambda r: [
        f"({k}) {c['status']}: {c['leaves']} leaves, {c['time_s']:.2f} s"
        + (f" counterexample {c['counterexample']} {c['values']}" if c["counterexample"] else "")
        for k, c in r["conditions"].items()])
    return 0 if all(r.status == "verified" for r in res.values()) else 1


def add_levels(p):
    o.add(p, o.SYSTEM)
    o.WEIGHTS.add(p, required=True)
    o.add(p, o.FORM)
    o.C2.add(p, help="default: the certified quadratic c2")
    o.add(p, o.METHOD, o.TOL, o.EPS, *o.SYSTEM_CHANGES)
    o.add_search(p)
    o.add(p, o.JSON)
    p.set_defaults(run=levels)


def levels(args) -> int:
    from ..certificates.certificate import find, paper_form_refused
    from ..certificates.quadratic import quadratic_certificate

    system = load(args)
    if args.form == "paper":
        paper_form_refused(system)
    mlp, P = network_and_P(system, args.weights)
    start = time.perf_counter()
    c2, c1 = args.c2, 0.0
    if c2 is None:
        q = quadratic_certificate(system, budget=budget(args))
        c2, c1, P = q.c2, q.c1, q.P
    lv = find(system, mlp, P, c2, c1, form=args.form, eps=args.eps, tol=args.tol, method=args.method,
              budget=budget(args, system.n), progress=not args.json)
    out = lv.summary() | {"system": system.name, "form": args.form, "c1": c1, "time_s": time.perf_counter() - start}

    def render(r):
        if r["form"] == "shell":
            s = r["searches"]["s"]
            return [f"{r['system']}: shell form, c2 = {r['c2']:.6g}, w2 = {r['w2']:.6g} (certified; "
                    f"{'stopped by its budget, ' if s['budget_spent'] else ''}best counterexample at W_N = "
                    f"{s['upper']:.6g}), {r['time_s']:.1f} s"]
        return [f"{r['system']}: c2 = {r['c2']:.6g}, w1 = {r['w1']:.6g}, w2 = {r['w2']:.6g} "
                f"({'certified' if r['valid'] else 'NOT certified'}; (b) holds up to c2 = {r['c2_b']:.6g}), "
                f"{r['time_s']:.1f} s"]
    emit(args, out, render)
    return 0 if lv.valid else 1


def add_export(p):
    o.add(p, o.SYSTEM)
    o.WEIGHTS.add(p, help=o.WEIGHTS.kwargs["help"] + "; not with --quadratic")
    p.add_argument("--quadratic", action="store_true",
                   help="export condition (q) of the quadratic certificate at --c1 and --c2: c1 <= V_P <= c2 => "
                        "V_P(f) - V_P <= -eps, g < 1 (no network; with disturbances, theta are inputs after x, "
                        "with their bounds: the condition holds for every theta)")
    o.C1.add(p, help="(q)'s inner level (--quadratic)")
    o.FORM.add(p, default=None, help=FORM_BY_W1)
    o.C2.add(p, required=True)
    o.add(p, o.W1)
    o.W2.add(p, help="the neural level (needed without --quadratic)")
    o.EPS.add(p, default=None, help="(c), (s): W_N(f(x)) - W_N(x) <= -eps (default 1e-6; 0: strict < 0); "
                                    "(q): V_P(f(x)) - V_P(x) <= -eps (default 1e-4, the certificates')")
    p.add_argument("--shell-from", type=float, help="start the shell of (c) at this level instead of w1")
    o.add(p, o.LYAPUNOV_LEVEL)
    o.LYAPUNOV.add(p, help="the Lyapunov candidate of (L) (default: the system's)")
    p.add_argument("--format", choices=["smt2", "vnnlib", "all"], default="all")
    p.add_argument("--dtype", choices=["float32", "float64"], default="float64",
                   help="of the ONNX model (float32 warns where its rounding reaches the margins)")
    o.add(p, *o.SYSTEM_CHANGES)
    o.OUT.add(p, help="folder to write (created if missing)")
    p.set_defaults(run=export)


def export(args) -> int:
    from ..exports.export import export

    formats = ("smt2", "vnnlib") if args.format == "all" else (args.format,)
    if args.quadratic:
        system, conds, what, levels = quadratic_export(args)
    else:
        missing = [k for k, v in (("--weights", args.weights), ("--w2", args.w2)) if v is None]
        if missing or args.c1 is not None:
            raise ValueError("export: " + (f"{' and '.join(missing)} needed for the neural conditions "
                                           "(or --quadratic for (q))" if missing else "--c1 goes with --quadratic"))
        args.eps = 1e-6 if args.eps is None else args.eps
        system = load(args)
        mlp, P = network_and_P(system, args.weights)
        w1 = form_and_w1(args)
        conds = conditions(args, system, mlp, P, crown=False)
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
        from ..exports.export import float32_margins

        for k, m in float32_margins(conds).items():
            if not m["float32_error"] < m["margin"]:
                print(f"warning: {k}: the float32 rounding error of {m['function']} "
                      f"({m['float32_error']:.2g}, at {m['points']} sampled points) is not below the "
                      f"condition's smallest sampled margin ({m['margin']:.2g}); a float32 verdict proves "
                      "little there: export in float64 (the default)", file=sys.stderr)
    return 0


def quadratic_export(args):
    """(system, conditions, what, levels) of `export --quadratic`: (q) at --c1 and --c2 for the
    system's P (the Lyapunov matrix of its linearisation, at Theta's centre with disturbances),
    on X x Theta with disturbances."""
    from ..certificates.quadratic import quadratic_condition
    from ..search.verify import Limit
    from ..truth.values import lyapunov_matrix

    given = [k for k, v in (("--weights", args.weights), ("--w1", args.w1), ("--w2", args.w2),
                            ("--lyapunov-level", args.lyapunov_level), ("--shell-from", args.shell_from))
             if v is not None]
    if given or args.c1 is None:
        raise ValueError("export --quadratic: " + (f"{', '.join(given)} belong to the neural conditions"
                                                   if given else "--c1 is needed"))
    if not 0 < args.c1 <= args.c2:
        raise ValueError(f"export --quadratic: 0 < c1 <= c2 needed, got c1 = {args.c1!r}, c2 = {args.c2!r}")
    args.eps = 1e-4 if args.eps is None else args.eps
    system = load(args)
    P = lyapunov_matrix(system.nominal().A)
    cond = quadratic_condition(system, P, args.c1, args.eps).with_premise(Limit("V", hi=args.c2))
    theta = " x ".join(f"{t} in [{lo:g}, {hi:g}]" for t, lo, hi in system.disturbances)
    what = "condition (q) of the quadratic certificate" + (f", for every theta: {theta}" if theta else "")
    return system, {"q": cond}, what, f"c1 = {args.c1!r}, c2 = {args.c2!r}, eps = {args.eps!r}"
