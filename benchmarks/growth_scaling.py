"""Benchmark: the growth's bounding stage on Dask workers, against one process, and what that
predicts for larger clusters.

The growth is a certificate's own (its core, grid and steps; power_4d by default settings of
chapter 8), run in this process, then on a local cluster of 1 and of 2 single-threaded
workers, the cells cut into `--pieces` parts. The bounding stage (every cell's enclosures)
runs on the workers; the rounds (table lookups on the grid) stay in the driver.

Printed: per run the wall time, the bounding and the rounds time, and whether the cells are
those of the in-process run. From the 1-worker run: the work per part t_i (its seconds inside
the worker), the overhead per task o (the bounding wall time less the sum of t_i, divided by
the parts) and the serial part (the rounds, and the driver's set-up). The projection for W
workers is the longest-processing-time-first schedule of the t_i + o on W workers, plus the
serial part.

    .venv/bin/python benchmarks/growth_scaling.py CERT.json [--cells N] [--pieces 64] [--threads 2]

Run it alone: it times the machine's cores.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from scaling import lpt  # benchmarks/scaling.py

from safedoa.certificates.grow import Growth, grow_region
from safedoa.certificates.region import load_region
from safedoa.search.cluster import Cluster


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("certificate", help="a certificate with growth (CERT.json), e.g. of chapter 8")
    ap.add_argument("--cells", type=int, help="grid cells (default: the certificate's grid)")
    ap.add_argument("--pieces", type=int, default=64)
    ap.add_argument("--threads", type=int, default=2, help="torch threads in-process (the workers use 1 each)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    region = load_region(args.certificate)
    core = region.core()
    settings = Growth.recorded(region.cert["growth"], **({"cells": args.cells, "shape": None} if args.cells else {}))
    system = region.system
    print(f"{system.name}: growth on {settings.grid(system)} cells, m = {settings.steps}, split {settings.split}")
    print("| run | wall s | bounding s | rounds s | grown cells | same cells |\n|---|---|---|---|---|---|")
    t = time.perf_counter()
    ref = grow_region(system, core, settings)
    wall = time.perf_counter() - t
    row = lambda name, w, r, same: print(f"| {name} | {w:.1f} | {r.times['bound_s']:.1f} | {r.times['rounds_s']:.1f} | "  # noqa: E731
                                         f"{r.cells.grown()} | {same} |", flush=True)
    row(f"in-process ({args.threads} threads)", wall, ref, "-")
    runs = {}
    for workers in (1, 2):
        with Cluster.start(workers=workers, pieces=args.pieces) as cluster:
            cluster.client.submit(sum, [1]).result()  # the workers are up before the clock starts
            t = time.perf_counter()
            runs[workers] = r = grow_region(system, core, settings, cluster=cluster)
            w = time.perf_counter() - t
        same = all(np.array_equal(a, b) for a, b in zip(ref.arrays(), r.arrays()))
        row(f"{workers} worker(s), {args.pieces} parts", w, r, same)
    one = runs[1]
    t_i = np.array(one.times["parts_s"])
    o = max(0.0, (one.times["bound_s"] - t_i.sum()) / len(t_i))
    serial = one.times["total_s"] - one.times["bound_s"]
    print(f"\nwork per part (1 worker): seconds min {t_i.min():.2f}, median {np.median(t_i):.2f}, max {t_i.max():.2f}, "
          f"sum {t_i.sum():.1f}; overhead per task {o * 1e3:.0f} ms; serial part (rounds) {serial:.1f} s")
    print("\n| workers | projected s | speed-up over 1 worker | efficiency |\n|---|---|---|---|")
    base = lpt(t_i + o, 1) + serial
    for w in (1, 2, 8, 32):
        p = lpt(t_i + o, w) + serial
        print(f"| {w} | {p:.1f} | {base / p:.1f}x | {100 * base / p / w:.0f}% |")
    print(f"\nScaling stops at {(t_i.sum() + serial) / (t_i.max() + serial):.1f}x: the rounds run in the driver, and "
          f"the largest part is {100 * t_i.max() / t_i.sum():.1f}% of the bounding work.")


if __name__ == "__main__":
    main()
