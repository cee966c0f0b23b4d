"""The `safedoa` command line: one sub-command per stage of the pipeline.

Every command that takes a SYSTEM accepts a registered name (`safedoa systems` lists them)
or a user file `path/to/file.py:NAME` defining a `safedoa.System` under NAME.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from .systems import REGISTRY, InvalidSystem, load_system
from .verify import VerificationError
from .values import ValueFunctions, safe_doa_grid


def _cmd_systems(args) -> int:
    for name, make in REGISTRY.items():
        s = make()
        box = " x ".join(f"[{lo:g}, {hi:g}]" for lo, hi in s.domain)
        print(f"{name:12s} n={s.n}  obstacles={len(s.g)}  dt={s.dt}  X={box}\n  {s.description}")
    return 0


def _cmd_doa(args) -> int:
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
    from .verify import Budget

    system = load_system(args.system)
    cert = quadratic_certificate(system, method=args.method, eps=args.eps, rel_tol=args.rel_tol,
                                 budget=Budget(time_s=args.time_budget), confirm=args.confirm,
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


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="safedoa", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"safedoa {__version__}")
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
    sp.add_argument("--time-budget", type=float, default=600.0, help="seconds (default 600)")
    sp.add_argument("--confirm", action="store_true", help="verify again from scratch at the found c2")
    sp.add_argument("--json", action="store_true", help="print one JSON object")
    sp.set_defaults(run=_cmd_quadratic)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (InvalidSystem, VerificationError, ValueError, FileNotFoundError) as exc:
        print(f"safedoa {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"safedoa {args.command}: interrupted", file=sys.stderr)
        return 130
