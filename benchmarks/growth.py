"""Benchmark: how much each certificate form certifies, and verified growth from it.

For each system: the quadratic ROA; the neural ROA of the paper's form ((a), (b), (c)) and of
the shell form ((s)); the region grown from the shell form's certified region by verified
backward reachability; the share of the true safe DOA each covers (grid of --grid points per
axis, 2-D; 15 per axis otherwise), where the time went, and the time `safedoa check` takes
to re-validate the shell certificate beside the time certify took. One JSON line per
system, then a table.

    .venv/bin/python benchmarks/growth.py --profile quick|paper [--systems van_der_pol benchmarks/user_systems.py:mine ...]
        [--cells N] [--steps M] [--split S] [--order 1|2] [--samples K] [--boxes B] [--search-s S]

Models are trained once into --out (or reused from there). Run it alone: two torch processes
on a 2-core machine slow each other down many times over.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import torch

from safedoa import load_system
from safedoa.certificates.certfile import write_certificate
from safedoa.certificates.grow import Growth
from safedoa.certificates.pipeline import certify
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.certificates.region import load_region
from safedoa.check import check_certificate
from safedoa.enclosures.network import load_model
from safedoa.learning.learner import settings_for, train
from safedoa.reports.montecarlo import monte_carlo
from safedoa.search.verify import Budget

SYSTEMS = ["van_der_pol", "two_machine", "benchmarks/user_systems.py:mine", "tests/user_systems.py:flow3", "power_4d"]
CELLS = {"quick": {2: 400_000, 3: 100_000, 4: 160_000}, "paper": {2: 1_000_000, 3: 400_000, 4: 614_656}}
# The paper profile's 4-D growth: 28^4 cells, split once (the default), second-order Taylor
# models. From the core of the book's power_4d-quick.json (c2 = 133.55 and its energy core) it
# grew 90.23% +- 0.59% of the safe DOA (20000 Monte Carlo points, 0 certified outside it) in
# 2001 s on 2 cores, partly shared; 24^4 the same way gave 88.31% +- 0.64% in 1861 s (shared),
# 24^4 with first order 86.88% in 618 s, and 36^4 unsplit (this profile's grid before) does
# not finish in an hour. End to end, `safedoa certify power_4d --model M --cells 614656
# --order 2` (the book's quick network, default budgets; nothing else running) took 1574 s
# (8.1 GB): c2 = 140.64, L <= 3.0456, 862460 grown cells, 90.23% +- 0.59%, 0 outside the DOA;
# since the rounds keep only each candidate's usable steps, the same command gives the same
# cells in at most 3.6 GiB (772 s, on a machine of this kind that ran the default certify of
# power_4d --no-lyapunov in 193 s where the first took 346 s; at the quick profile, on one
# machine, the growth's peak fell from 4.05 to 1.87 GiB);
# `safedoa check` re-proved it in 1675 s in one process (1.1 GB), and in 936 s on its default
# 2 local Dask workers (1.6 GB in all).
ORDER = {"quick": {2: 1, 3: 1, 4: 1}, "paper": {2: 1, 3: 1, 4: 2}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=["quick", "paper"], default="quick")
    ap.add_argument("--systems", nargs="*", default=SYSTEMS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cells", type=int, help="grid cells of the growth (default: by profile and dimension)")
    ap.add_argument("--steps", type=int, default=None, help="most steps of a grown cell (default: grow.default_steps)")
    ap.add_argument("--split", type=int, default=None, help="splits of border cells (default: grow.default_split)")
    ap.add_argument("--order", type=int, choices=(1, 2), default=None,
                    help="Taylor order of the affine form (default: by profile and dimension, ORDER)")
    ap.add_argument("--samples", type=int, default=200_000, help="Monte Carlo points in 3-D and more")
    ap.add_argument("--boxes", type=int, default=50_000_000, help="boxes per neural level search")
    ap.add_argument("--search-s", type=float, default=600.0, help="seconds per neural level search (a safety net)")
    ap.add_argument("--grid", type=int, default=401, help="points per axis for the 2-D coverage (default 401)")
    ap.add_argument("--out", default="benchmarks/out", help="folder for the models and certificates")
    args = ap.parse_args(argv)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, profile {args.profile}")
    rows = []
    for spec in args.systems:
        system = load_system(spec)
        model = Path(args.out) / f"{system.name}-{args.profile}-{args.seed}.npz"
        start = time.perf_counter()
        if model.is_file():
            mlp = load_model(model, system.n)
        else:
            mlp = train(system, settings_for(system, args.profile), seed=args.seed, out=model, progress=False)
        train_s = mlp.metadata.get("wall_time_s", time.perf_counter() - start)
        budget = Budget(time_s=args.search_s, boxes=args.boxes)
        grid = args.grid if system.n == 2 else 15
        q = quadratic_certificate(system)
        common = dict(model_file=str(model.resolve()), grid=grid, budget=budget, quadratic=q)
        paper, _ = certify(system, mlp, form="paper", **common)
        cells = args.cells or CELLS[args.profile][min(system.n, 4)]
        order = args.order or ORDER[args.profile][min(system.n, 4)]
        shell, leaves = certify(system, mlp, grow=Growth(cells=cells, steps=args.steps, split=args.split, order=order),
                                **common)
        path = write_certificate(shell, leaves, Path(args.out) / f"{system.name}-{args.profile}-{args.seed}.json")
        start = time.perf_counter()
        checked = check_certificate(path)
        check_s = time.perf_counter() - start
        sa, pa, s = shell["areas"], paper["areas"], shell["levels"]["searches"]["s"]
        row = {"system": system.name, "n": system.n, "profile": args.profile, "train_s": train_s,
               "quadratic_s": q.times["total_s"], "c2_quadratic": q.c2,
               "paper_verified": paper["verified"], "paper_w1": paper["w1"], "paper_w2": paper["w2"],
               "shell_w2": shell["w2"], "shell_search_stopped": s["budget_spent"], "shell_search_boxes": s["boxes"],
               "shell_best_counterexample_W": s["upper"],
               "quadratic_coverage": sa["quadratic_coverage"],
               "paper_coverage": pa["neural_coverage"] if paper["verified"] else 0.0,
               "lyapunov_level": shell.get("lyapunov", {}).get("level"),
               "lyapunov_coverage": sa.get("lyapunov_coverage", 0.0),
               "shell_coverage": sa["union_coverage"], "grown_coverage": sa["grown_coverage"],
               "grown_outside_doa": sa["grown_outside_doa"], "cells": shell["growth"]["shape"],
               "grown_cells": shell["growth"]["grown_cells"], "rounds": shell["growth"]["rounds"],
               "paper_levels_s": paper["times"]["levels_s"] + paper["times"]["final_verify_s"],
               "shell_levels_s": shell["times"]["levels_s"] + shell["times"]["final_verify_s"],
               "growth_s": shell["times"]["growth_s"], "certify_s": shell["times"]["total_s"],
               "check_valid": checked["valid"], "check_s": check_s}
        if system.n >= 3:
            mc = monte_carlo(load_region(path), args.samples)
            row |= {"mc_true_doa_of_X": str(mc["true_doa"]), "mc_certified_of_doa": str(mc["certified_of_doa"]),
                    "mc_certified_outside_doa": mc["certified_outside_doa"]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    keys = ["quadratic_coverage", "paper_coverage", "lyapunov_coverage", "shell_coverage", "grown_coverage", "quadratic_s",
            "paper_levels_s", "shell_levels_s", "growth_s", "certify_s", "check_s"]
    print(f"{'system':13s}" + "".join(f"{k:>20s}" for k in keys))
    for r in rows:
        print(f"{r['system']:13s}" + "".join(f"{r[k]:20.4g}" for k in keys)
              + (f"   Monte Carlo: {r['mc_certified_of_doa']} of the safe DOA" if "mc_certified_of_doa" in r else ""))


if __name__ == "__main__":
    main()
