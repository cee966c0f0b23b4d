"""Benchmark: bounds of the decrease W_N(f(x)) - W_N(x) of condition (c), first-order (the
gradient of each term alone) against the segment form (`netbounds.segment_gradient`, the
tight stage), on a network of the 4-D power system.

1. Boxes of four widths centred on points of the shell w1 <= W_N <= w1 + 0.1: median
   overestimate of the upper bound over the centre value, share of boxes on which the
   decrease is proven, microseconds per box.
2. Condition (c) on a thin shell (w1 <= W_N <= w1 + 0.0134) inside small boxes around three
   points of that shell, verified with each form: status, boxes, seconds.

    .venv/bin/python benchmarks/decrease.py [--model FILE.npz] [--w1 W] [--side 0.4]

Default model: the paper-profile network of benchmarks/neural.py (benchmarks/out/power_4d-paper-0.npz)
if present, else the authors' network in ../shared/reference/power_4d.npz (then pass --w1,
e.g. their 0.00818). Run it alone.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from safedoa.certificates.certificate import condition_c, functions
from safedoa.enclosures.netbounds import NetworkFunction
from safedoa.enclosures.network import load_model
from safedoa.problem.systems import power_4d
from safedoa.search.verify import Budget, Condition, verify
from safedoa.truth.values import lyapunov_matrix

HERE = Path(__file__).resolve().parent
DEFAULTS = [HERE / "out" / "power_4d-paper-0.npz", HERE.parents[1] / "shared" / "reference" / "power_4d.npz"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=next((str(p) for p in DEFAULTS if p.is_file()), None))
    ap.add_argument("--w1", type=float, default=0.2066,
                    help="inner level of the shell; default: w1 of the paper-profile network at c2 = 140.63")
    ap.add_argument("--side", type=float, default=0.4, help="side of the boxes of part 2")
    args = ap.parse_args(argv)
    if args.model is None:
        ap.error("no model: pass --model FILE.npz")
    system, mlp = power_4d(), load_model(args.model, 4)
    fns = functions(system, mlp, lyapunov_matrix(system.A))
    first = NetworkFunction(mlp, "dW", system.states, system.f, crown=False)
    gen = torch.Generator().manual_seed(1)
    x = torch.from_numpy(system.lo) + torch.from_numpy(system.hi - system.lo) * torch.rand(
        400_000, 4, generator=gen, dtype=torch.float64)
    with torch.no_grad():
        W = mlp(x)
    w1 = args.w1
    print(f"# {args.model}: torch {torch.__version__}, {torch.get_num_threads()} threads; w1 = {w1:.4f}")
    centres = x[(W >= w1) & (W <= w1 + 0.1)][:2000]
    with torch.no_grad():
        d0 = fns["dW"](centres)
    print(f"decrease at 2000 shell points: median {float(d0.median()):.3e}, largest {float(d0.max()):.3e}")
    for h in (0.1, 0.05, 0.025, 0.0125):
        lo, hi = centres - h / 2, centres + h / 2
        row = []
        for name, fn, tight in (("first-order", first, False), ("segment", fns["dW"], True)):
            t = time.perf_counter()
            _, U, _ = fn.bounds_and_widths(lo, hi, tight=tight)
            us = 1e6 * (time.perf_counter() - t) / len(centres)
            row.append(f"{name} +{float((U - d0).median()):.2e}, proven {float((U < 0).double().mean()):.3f}, {us:5.0f} us/box")
        print(f"box side {h:<6}: " + "; ".join(row), flush=True)
    with torch.no_grad():
        Wc = mlp(centres)
    thin = centres[(Wc > w1 + 0.0015) & (Wc < w1 + 0.0055)][:3].numpy()
    for c0 in thin:
        for name, fn in (("segment", fns["dW"]), ("first-order", first)):
            cond = condition_c(system, {**fns, "dW": fn}, w1, w1 + 0.0134)
            cond = Condition(cond.functions, c0 - args.side / 2, c0 + args.side / 2, cond.premise, cond.conclusion, cond.name)
            r = verify(cond, Budget(time_s=120), record_leaves=False)
            print(f"(c) around {np.round(c0, 2)}, side {args.side}: {name:11s} {r.status}, "
                  f"{r.stats.boxes} boxes, {r.stats.total_s:.1f} s", flush=True)


if __name__ == "__main__":
    main()
