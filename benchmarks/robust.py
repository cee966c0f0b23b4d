"""Benchmark: certified robust safe regions under bounded disturbances (the paper's future work,
Section XI), against the outer estimate of the robust safe DOA.

For each system and disturbance interval: the quadratic certificate with disturbances (P common
to all theta, c1 from the worst case, c2 on X x Theta), the growth from it with a fresh theta
at every step, both re-proved by check's own code (`checker.check_cells` with theta); uniform
points of X (seed 0) against the adversaries of `safedoa.robust.outer_estimate` over --steps
steps: the share of X no adversary breaks (an over-approximation of D_Theta), the certified
share of it (a lower bound of the true share), the certified points some adversary breaks
(0 for a sound region), and the nominal safe DOA's share beside it (delta = 0). The neural
core is left out: its learner and its (s) are not robust yet. One JSON line per case, then a
table.

    .venv/bin/python benchmarks/robust.py [--deltas 0 0.1 0.2 0.3] [--cells N] [--samples K] [--steps M]
        [--value van_der_pol_mu=MODEL.npz two_machine_damping=MODEL.npz]

--value adds the value-guided adversary (theta maximising W(f(x, theta))) for a system, with
W a network of its nominal system (for example chapter 6's and 7's quick networks).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from safedoa.grow import Growth
from safedoa.pipeline import certify_robust
from safedoa.robust import outer_estimate
from safedoa.systems import two_machine_damping, van_der_pol_mu


def case(system, cells, samples, steps, W=None) -> dict:
    r = certify_robust(system, Growth(cells=cells))
    t0 = time.perf_counter()
    x = system.lo + (system.hi - system.lo) * np.random.default_rng(0).random((samples, system.n))
    out = outer_estimate(system, x, steps=steps, P=r.quadratic.P, W=W)
    q = r.quadratic
    quad = np.einsum("bi,ij,bj->b", x, q.P, x) <= q.c2
    certified = r.contains(x)
    kept = ~out.broken
    return {"system": system.name, "Theta": [[str(s), lo, hi] for s, lo, hi in system.disturbances],
            "c1": q.c1, "c2": q.c2, "grown_cells": r.growth.cells.grown(), "check": r.checked["ok"],
            "outer_share_of_X": float(kept.mean()), "certified_of_outer": float((certified & kept).sum() / kept.sum()),
            "quadratic_of_outer": float((quad & kept).sum() / kept.sum()),
            "certified_broken": int((certified & out.broken).sum()), "undecided": int(out.undecided.sum()),
            "adversaries": list(out.adversaries),
            "times": r.times | {"adversaries_s": time.perf_counter() - t0}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deltas", type=float, nargs="*", default=[0.0, 0.1, 0.2, 0.3],
                    help="Van der Pol's damping in [1 - delta, 1 + delta]")
    ap.add_argument("--cells", type=int, default=None, help="growth cells (default: the dimension's)")
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--steps", type=int, default=20000, help="steps of each adversary")
    ap.add_argument("--value", nargs="*", default=[], metavar="SYSTEM=MODEL",
                    help="a nominal network for the value-guided adversary of SYSTEM (its name)")
    args = ap.parse_args(argv)
    from safedoa.network import load_model

    values = {}
    for item in args.value:
        name, _, path = item.partition("=")
        values[name] = load_model(path, 2)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    systems = [van_der_pol_mu(d) for d in args.deltas] + [two_machine_damping(0.4, 0.6)]
    rows = []
    for s in systems:
        r = case(s, args.cells, args.samples, args.steps, values.get(s.name))
        print(json.dumps(r), flush=True)
        rows.append(r)
    head = ("system", "Theta", "c2", "outer share of X", "certified of outer", "quadratic of outer",
            "certified broken", "check", "quadratic + growth s", "adversaries s")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        t = r["times"]
        cells = (r["system"], ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, lo, hi in r["Theta"]), f"{r['c2']:.3f}",
                 f"{100 * r['outer_share_of_X']:.1f}%", f"{100 * r['certified_of_outer']:.1f}%",
                 f"{100 * r['quadratic_of_outer']:.1f}%", str(r["certified_broken"]), "valid" if r["check"] else "REFUSED",
                 f"{t['quadratic_s'] + t['growth_s']:.0f}", f"{t['adversaries_s']:.0f}")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
