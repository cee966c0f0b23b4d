"""Benchmark: the controlled case (the book's chapter 11) with the defaults a user types,
`safedoa certify SYSTEM --out C.json` and `safedoa check C.json`, each a new process.

For each system with inputs: the wall time of certify and of check, check's verdict, the
certified share of the reference estimate of the safe null-controllability region (and the
core's), the grown cells, and the closed loop of the certificate's own feedback from
--points points drawn uniformly in the certified region (`control.closed_loop`, 2000 steps:
failures = a decision outside R, a control outside U, an unsafe state, or |x| >= 1e-3 at the
end). One JSON line per system, then a table.

    .venv/bin/python benchmarks/controlled.py [--systems pendulum_torque double_integrator pendulum_actuator] [--points K]
        [--steps M]

Run it alone: two torch processes on a 2-core machine slow each other down.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def _run(args: list) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "safedoa", *args], capture_output=True, text=True)
    return time.perf_counter() - start, p


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", nargs="*", default=["pendulum_torque", "double_integrator", "pendulum_actuator"])
    ap.add_argument("--points", type=int, default=20_000, help="closed-loop points drawn in R")
    ap.add_argument("--out", default="benchmarks/out/controlled", help="folder for the certificates")
    ap.add_argument("--steps", type=int, help="certify's --steps: the most steps a cell holds its control (default: "
                                              "certify's, 1 in 2-D)")
    args = ap.parse_args(argv)
    from safedoa import Controller, load_system
    from safedoa.certificates.control import closed_loop
    from safedoa.certificates.region import load_region

    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.systems:
        out = Path(args.out) / f"{name}.json"
        for old in Path(args.out).glob(f"{name}.*"):
            old.unlink()
        wall, p = _run(["certify", name, "--out", str(out), "--json"] + ([] if args.steps is None else
                                                                          ["--steps", str(args.steps)]))
        if not out.is_file():
            print(f"{name}: certify wrote nothing (exit {p.returncode}): {p.stderr[-2000:]}", file=sys.stderr)
            continue
        check_s, c = _run(["check", str(out), "--json"])
        cert, system = json.loads(out.read_text()), load_system(name)
        region, kappa = load_region(out), Controller.load(out)
        rng, x = np.random.default_rng(0), np.zeros((0, system.n))
        while len(x) < args.points:
            y = rng.uniform(system.lo, system.hi, (20 * args.points, system.n))
            x = np.concatenate([x, y[region.contains(y)[0]]])
        sim = closed_loop(system, kappa, x[:args.points], 2000)
        a = cert["areas"]
        row = {"system": name, "certify_s": wall, "check_s": check_s, "valid": json.loads(c.stdout)["valid"],
               "core": a["quadratic_coverage"], "share": a["certified_coverage"], "reference": a["true_doa"],
               "cells": cert["growth"]["grown_cells"], "outside_reference": a["grown_outside_doa"], "closed_loop": sim}
        print(json.dumps(row))
        rows.append(row)
    print(f"\n{'system':18s} {'certify':>8s} {'check':>7s} {'core':>6s} {'share':>6s} {'cells':>7s} closed loop")
    for r in rows:
        s = r["closed_loop"]
        print(f"{r['system']:18s} {r['certify_s']:7.1f}s {r['check_s']:6.1f}s {r['core']:6.1%} {r['share']:6.1%} "
              f"{r['cells']:7d} {s['failures']} failures of {s['points']}" + ("" if r["valid"] else "  INVALID"))


if __name__ == "__main__":
    main()
