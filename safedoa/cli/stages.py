"""The commands of one stage each: `systems`, `doa`, `quadratic`, `train`, `evaluate`."""
from __future__ import annotations

import time

from . import options as o
from .common import budget, emit, load, load_system


def add_systems(p):
    p.set_defaults(run=systems)


def systems(args) -> int:
    from ..problem.catalog import CATALOG

    for entry in CATALOG.values():
        print(entry.line())
    return 0


def add_doa(p):
    o.add(p, o.SYSTEM)
    o.GRID.add(p, type=int, default=201, help="grid points per axis (default 201)")
    p.add_argument("--max-steps", type=int, default=20000, help="simulation steps before 'undecided'")
    o.add(p, o.JSON)
    p.set_defaults(run=doa)


def doa(args) -> int:
    from ..truth.values import ValueFunctions, safe_doa_grid

    system = load_system(args.system)
    values = ValueFunctions(system, max_steps=args.max_steps)
    start = time.perf_counter()
    result = safe_doa_grid(values, args.grid, progress=not args.json).summary()
    out = result | {"system": system.name, "n": system.n, "grid": args.grid, "time_s": time.perf_counter() - start}
    emit(args, out, lambda r: [f"{r['system']}: safe DOA area inside X = {r['area']:.4f} "
                               f"({100 * r['fraction']:.2f}% of X, grid {r['grid']}^{r['n']}, {r['time_s']:.1f} s)"]
                              + [f"  {k}: {v}" for k, v in r["outcomes"].items()])
    return 0


def add_quadratic(p):
    o.add(p, o.SYSTEM, o.METHOD, o.QUAD_EPS)
    p.add_argument("--rel-tol", type=float, default=1e-3, help="relative gap at which the search stops")
    o.add_search(p)
    p.add_argument("--confirm", action="store_true", help="verify again from scratch at the found c2")
    o.add(p, o.JSON)
    p.set_defaults(run=quadratic)


def quadratic(args) -> int:
    from ..certificates.quadratic import quadratic_certificate

    system = load_system(args.system)
    cert = quadratic_certificate(system, method=args.method, eps=args.eps, rel_tol=args.rel_tol,
                                 budget=budget(args), confirm=args.confirm, progress=not args.json)
    emit(args, cert.summary(), lambda r: [
        f"{r['system']}: P = {[[round(v, 4) for v in row] for row in r['P']]}",
        f"  c1 = {r['c1']:.4f} (B = [-R, R], R = {[round(x, 4) for x in r['B_radius']]})",
        f"  c2_max = {r['c2_max']:.4f}",
        f"  c2 = {r['c2']:.6f} {r['status']} ({r['method']}; optimum <= {r['c2_upper']:.6f}, "
        f"counterexample {r['counterexample']})",
        f"  {r['leaves']} leaf boxes, {r['boxes']} boxes, {r['times']['total_s']:.2f} s"])
    return 0 if cert.status == "verified" else 1


def add_train(p):
    o.add(p, o.SYSTEM, o.PROFILE, o.SEED)
    o.OUT.add(p, help="model file to write (.npz)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting by name (repeatable), e.g. --set epochs=5 --set hidden=20,20")
    p.add_argument("--device", choices=["cpu", "cuda"], help="default: the profile's (cpu)")
    p.add_argument("--resume", action="store_true", help="continue from OUT.ckpt")
    o.add(p, *o.SYSTEM_CHANGES)
    p.set_defaults(run=train)


def train(args) -> int:
    from ..learning.learner import settings_for, train

    system = load(args)  # with disturbances: the robust Zubov equation
    settings = settings_for(system, args.profile).parse(args.set)
    if args.device:
        settings = settings.replace(device=args.device)
    mlp = train(system, settings, seed=args.seed, out=args.out, resume=args.resume, progress=True)
    m = mlp.metadata
    h = m["history"][-1]
    print(f"{system.name}: alpha(x) = {m['alpha']:.6g} |x|^2 (mu = {m['mu']:.6g}, alpha_scale = {m['alpha_scale']:.6g}, "
          f"{'chosen from the data' if m['alpha_scale_auto'] else 'as set'})")
    print(f"{system.name}: wrote {args.out} ({'x'.join(map(str, mlp.hidden))} tanh, "
          f"{settings.epochs} epochs + {settings.refine_rounds} refinement rounds, {m['wall_time_s']:.1f} s; "
          f"last epoch loss {h['loss']:.3e}, residual {h['residual']:.3e}, data {h['data']:.3e})")
    if settings.refine_rounds:
        print("counterexamples of (c) the refinement rounds found (short of the decrease / unsafe): " + ", ".join(
            f"{e['counterexamples_decrease']}/{e['counterexamples_unsafe']}" for e in m["history"][settings.epochs:]))
    return 0


def add_evaluate(p):
    o.add(p, o.SYSTEM)
    o.MODEL.add(p, required=True)
    o.GRID.add(p, type=int, default=201, help="grid points per axis of the true safe DOA (default 201)")
    o.add(p, *o.SYSTEM_CHANGES, o.JSON)
    p.set_defaults(run=evaluate)


def evaluate(args) -> int:
    from ..enclosures.network import load_model
    from ..learning.learner import evaluate

    system = load(args)
    result = evaluate(system, load_model(args.model, system.n), grid=args.grid, progress=not args.json)
    emit(args, result | {"system": system.name}, lambda r: [
        f"{r['system']}: Zubov residual mean {r['residual_mean']:.3e}, max {r['residual_max']:.3e}; "
        f"data RMSE {r['data_rmse']:.3e}; best IoU {r['best_iou']:.4f} at level {r['best_level']:.3f}; "
        f"W_N(0) = {r['W0']:.3e}; alpha(x) = {r['alpha']:.6g} |x|^2"]
        + [f"  IoU({{W_N < {lv}}}, true safe DOA) = {v:.4f}" for lv, v in r["iou"].items()])
    return 0
