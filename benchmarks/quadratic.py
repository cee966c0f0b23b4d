"""Benchmark: the quadratic certificate's c2 by direct level search and by bisection with
restarts (the paper's method), for each paper system. Prints wall times, their ratio and
the boxes processed.

    .venv/bin/python benchmarks/quadratic.py [--profile quick|paper] [--systems van_der_pol ...]

quick: the 2-D systems only. paper: all three, the 4-D one included (minutes).
"""
from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from safedoa import load_system
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.search.verify import Budget

PROFILES = {"quick": ["van_der_pol", "two_machine"], "paper": ["van_der_pol", "two_machine", "power_4d"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=list(PROFILES), default="quick")
    ap.add_argument("--systems", nargs="*")
    ap.add_argument("--methods", nargs="*", default=["direct", "bisection"])
    ap.add_argument("--time-budget", type=float, default=1200.0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    print(f"# {platform.processor() or platform.machine()}, torch threads {torch.get_num_threads()}")
    for name in args.systems or PROFILES[args.profile]:
        system = load_system(name)
        row = {"system": name}
        for method in args.methods:
            t = time.perf_counter()
            cert = quadratic_certificate(system, method=method, budget=Budget(time_s=args.time_budget))
            wall = time.perf_counter() - t
            row[method] = {"c1": cert.c1, "c2": cert.c2, "c2_upper": cert.c2_upper,
                           "status": cert.status, "wall_s": wall, "boxes": cert.boxes,
                           "times": cert.times}
            print(f"{name:12s} {method:9s} c1={cert.c1:.4f} c2={cert.c2:.6f} (<= {cert.c2_upper:.6f}) "
                  f"{cert.status} wall={wall:.2f}s boxes={cert.boxes}", flush=True)
        if "direct" in row and "bisection" in row:
            row["ratio"] = row["bisection"]["wall_s"] / row["direct"]["wall_s"]
            print(f"{name:12s} bisection / direct = {row['ratio']:.2f}x", flush=True)
        rows.append(row)
    if args.json:
        print(json.dumps(rows))


if __name__ == "__main__":
    main()
