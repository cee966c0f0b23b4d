"""Benchmark: a certificate against Monte Carlo. Uniform points of X (a fixed seed), each
simulated on its own in plain float64 (the system's torch map, nothing of the certificate
code) until it enters the certified quadratic ROA {V_P <= c2} (whose points converge) or
leaves S, for at most --steps steps (a point still undecided then counts as outside the safe
DOA, which only makes the soundness count stricter). Prints the true safe DOA's share of X
and the certified region's share of the DOA, with 95% confidence intervals (normal
approximation), and the number of certified points that are not in the safe DOA (0 for a
sound certificate).

    .venv/bin/python benchmarks/montecarlo.py CERT.json [--samples 200000] [--seed 0] [--steps 6000]
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch

from safedoa.region import load_region


def in_safe_doa(system, P, c2, x, steps: int) -> np.ndarray:
    x = torch.as_tensor(x, dtype=torch.float64)
    P = torch.as_tensor(P, dtype=torch.float64)
    idx, inside = torch.arange(len(x)), torch.zeros(len(x), dtype=torch.bool)
    with torch.no_grad():
        for _ in range(steps):
            there = torch.einsum("bi,ij,bj->b", x, P, x) <= c2
            inside[idx[there]] = True
            go = ~there & (system.g_torch(x) < 1) & torch.isfinite(x).all(1)
            idx, x = idx[go], x[go]
            if not len(idx):
                break
            x = system.f_torch(x)
    return inside.numpy()


def share(k: int, n: int) -> str:
    p = k / n
    half = 1.96 * math.sqrt(max(p * (1 - p), 1e-300) / n)
    return f"{100 * p:.2f}% +- {100 * half:.2f}%"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("certificate")
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=6000)
    args = ap.parse_args(argv)
    region = load_region(args.certificate)
    system = region.system
    rng = np.random.default_rng(args.seed)
    x = system.lo + (system.hi - system.lo) * rng.random((args.samples, system.n))
    t0 = time.perf_counter()
    doa = in_safe_doa(system, region.P, region.c2, x, args.steps)
    certified, part = region.contains(x)
    parts = {p: int(sum(1 for q, c in zip(part, certified) if c and q == p)) for p in set(part) if p}
    out = {"certificate": args.certificate, "samples": args.samples, "seed": args.seed,
           "true_doa_share_of_X": share(int(doa.sum()), args.samples),
           "certified_share_of_X": share(int(certified.sum()), args.samples),
           "certified_share_of_doa": share(int((certified & doa).sum()), int(doa.sum())),
           "certified_points_outside_doa": int((certified & ~doa).sum()), "first_part_of_certified_points": parts,
           "seconds": round(time.perf_counter() - t0, 1)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
