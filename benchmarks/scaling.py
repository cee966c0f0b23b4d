"""Benchmark: a 4-D level search split over Dask workers, against the in-process run, and
what that predicts for larger clusters.

The search is the quadratic certificate's level search on power_4d (c2 = the largest level
of V_P with c1 <= V_P <= c2 => dV_P <= -eps, g < 1), to the relative tolerance 1e-3 with a
box budget (a count) per search. It runs in this process, then on a local cluster of 1 and
of 2 single-threaded workers, the root box cut into `--pieces` pieces.

Printed: c2 and its upper bound for each run, the wall time, and per piece the boxes and
seconds it took. From the 1-worker run: the work per piece t_i (its seconds), the overhead
per task o (the 1-worker wall time less the sum of t_i, divided by the pieces) and the
serial part (driver set-up and merge, measured in-process as the time outside the search).
The projection for W workers is the longest-processing-time-first schedule of the t_i + o
on W workers, plus the serial part. It assumes the pieces' work stays as measured; with
many workers the pieces start together, before any of them has found a counterexample to
share, so they prune less than they did one after another: the projection is optimistic.

    .venv/bin/python benchmarks/scaling.py [--pieces 64] [--boxes 50000000] [--threads 1]

Run it alone: it times the machine's cores.
"""
from __future__ import annotations

import argparse
import heapq
import time

import numpy as np
import torch

from safedoa import load_system
from safedoa.certificates.quadratic import best_c1, c2_max, lyapunov_matrix, quadratic_condition
from safedoa.search.cluster import Cluster
from safedoa.search.verify import Budget, level_search


def lpt(times, workers: int) -> float:
    """Makespan of the longest-processing-time-first schedule of `times` on `workers`."""
    load = [0.0] * workers
    heapq.heapify(load)
    for t in sorted(times, reverse=True):
        heapq.heapreplace(load, load[0] + t)
    return max(load)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", default="power_4d")
    ap.add_argument("--pieces", type=int, default=64)
    ap.add_argument("--boxes", type=int, default=50_000_000, help="box budget of each search (a count)")
    ap.add_argument("--rel-tol", type=float, default=1e-3)
    ap.add_argument("--threads", type=int, default=1, help="torch threads in-process (the workers use 1 each)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    system = load_system(args.system)
    t0 = time.perf_counter()
    P = lyapunov_matrix(system.A)
    c1, _ = best_c1(system, P)
    cond = quadratic_condition(system, P, c1, 1e-4)
    cap = c2_max(P, system.lo, system.hi)
    serial = time.perf_counter() - t0
    budget = Budget(boxes=args.boxes)
    print(f"{system.name}: level search of V_P, c1 = {c1:.6g}, cap {cap:.6g}, rel_tol {args.rel_tol}, "
          f"budget {args.boxes} boxes per search; set-up {serial:.2f} s")
    print("| run | c2 (certified) | upper | boxes | budget spent | wall s |\n|---|---|---|---|---|---|")
    t = time.perf_counter()
    ref = level_search(cond, "V", cap, rel_tol=args.rel_tol, budget=budget, record_leaves=False)
    wall = {"in-process": time.perf_counter() - t}
    print(f"| in-process ({args.threads} thread) | {ref.lower:.6f} | {ref.upper:.6f} | {ref.stats.boxes} | "
          f"{ref.budget_spent} | {wall['in-process']:.1f} |", flush=True)
    runs = {}
    for workers in (1, 2):
        with Cluster.start(workers=workers, pieces=args.pieces) as cluster:
            cluster.client.submit(sum, [1]).result()  # the workers are up before the clock starts
            t = time.perf_counter()
            r = level_search(cond, "V", cap, rel_tol=args.rel_tol, budget=Budget(boxes=args.boxes, cluster=cluster),
                             record_leaves=False)
            wall[workers] = time.perf_counter() - t
        runs[workers] = r
        ok = abs(r.lower - ref.lower) <= args.rel_tol * abs(ref.upper)
        print(f"| {workers} worker(s), {args.pieces} pieces | {r.lower:.6f} | {r.upper:.6f} | {r.stats.boxes} | "
              f"{r.budget_spent} | {wall[workers]:.1f} |  (within tolerance of in-process: {ok})", flush=True)
    pieces = runs[1].pieces
    t_i = np.array([p["seconds"] for p in pieces])
    b_i = np.array([p["boxes"] for p in pieces])
    o = max(0.0, (wall[1] - t_i.sum()) / len(t_i))
    print(f"\nwork per piece (1 worker): boxes min {b_i.min()}, median {int(np.median(b_i))}, max {b_i.max()}; "
          f"seconds min {t_i.min():.2f}, median {np.median(t_i):.2f}, max {t_i.max():.2f}, sum {t_i.sum():.1f}")
    print(f"overhead per task {o * 1e3:.1f} ms; serial part {serial:.2f} s; "
          f"largest piece {100 * t_i.max() / t_i.sum():.1f}% of the work")
    print("\n| workers | projected s | speed-up over 1 worker | efficiency |\n|---|---|---|---|")
    one = lpt(t_i + o, 1) + serial
    for w in (1, 2, 8, 32, 64):
        p = lpt(t_i + o, w) + serial
        print(f"| {w} | {p:.1f} | {one / p:.1f}x | {100 * one / p / w:.0f}% |")
    print(f"\nmeasured 2 workers: {wall[2]:.1f} s (projected {lpt(t_i + o, 2) + serial:.1f} s). "
          f"Scaling stops at {t_i.sum() / t_i.max():.1f}x, the total work over the largest piece: "
          "beyond that, more pieces are needed (--pieces), and the shared bound arrives later.")


if __name__ == "__main__":
    main()
