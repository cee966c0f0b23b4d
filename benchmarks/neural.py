"""Benchmark: train W_N and certify it, for each paper system in a profile.

For each system: training wall time and time per epoch, the Zubov residual and best IoU on a
grid (`safedoa evaluate`), the quadratic certificate, the neural levels by direct level
search (and by bisection with restarts with --bisection), the certified areas and their
coverage of the true safe DOA. One JSON line per system, then a table.

    .venv/bin/python benchmarks/neural.py --profile quick|paper [--systems van_der_pol ...] [--bisection]

Run it alone: two torch processes on a 2-core machine slow each other down many times over.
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
from safedoa.certificates.certificate import find_levels
from safedoa.certificates.pipeline import certify
from safedoa.learning.learner import evaluate, settings_for, train

SYSTEMS = ["van_der_pol", "two_machine", "power_4d"]
GRID = {2: 201, 4: 15}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=["quick", "paper"], default="quick")
    ap.add_argument("--systems", nargs="*", default=SYSTEMS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bisection", action="store_true", help="also find the levels by bisection with restarts")
    ap.add_argument("--out", default="benchmarks/out", help="folder for the models and certificates")
    args = ap.parse_args(argv)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, profile {args.profile}")
    rows = []
    for name in args.systems:
        system = load_system(name)
        s = settings_for(system, args.profile)
        model = Path(args.out) / f"{name}-{args.profile}-{args.seed}.npz"
        mlp = train(system, s, seed=args.seed, out=model, progress=False)
        t = mlp.metadata["times"]
        ev = evaluate(system, mlp, s, grid=GRID[min(system.n, 4)])
        cert, _ = certify(system, mlp, model_file=str(model), grid=GRID[min(system.n, 4)], form="paper")
        row = {"system": name, "profile": args.profile, "train_s": t["total_s"], "data_s": t["data_s"],
               "epoch_s": sum(t["epochs_s"]) / len(t["epochs_s"]), "residual_mean": ev["residual_mean"],
               "best_iou": ev["best_iou"], "c1": cert["c1"], "c2_quadratic": cert["c2_quadratic"],
               "c2": cert["c2"], "w1": cert["w1"], "w2": cert["w2"], "verified": cert["verified"],
               **{k: cert["areas"][k] for k in ("true_doa", "quadratic_coverage", "neural_coverage", "union_coverage")},
               "quadratic_s": cert["times"]["quadratic_s"], "levels_s": cert["times"]["levels_s"],
               "final_verify_s": cert["times"]["final_verify_s"]}
        if args.bisection:
            start = time.perf_counter()
            from safedoa.certificates.quadratic import quadratic_certificate
            q = quadratic_certificate(system)
            lv = find_levels(system, mlp, q.P, q.c2, q.c1, method="bisection")
            row |= {"levels_bisection_s": time.perf_counter() - start - q.times["total_s"], "w2_bisection": lv.w2}
        rows.append(row)
        print(json.dumps(row), flush=True)
    keys = ["train_s", "epoch_s", "residual_mean", "best_iou", "c1", "c2", "w1", "w2", "quadratic_coverage",
            "neural_coverage", "union_coverage", "levels_s"] + (["levels_bisection_s"] if args.bisection else [])
    print(f"{'system':13s}" + "".join(f"{k:>19s}" for k in keys))
    for r in rows:
        print(f"{r['system']:13s}" + "".join(f"{r[k]:19.4g}" for k in keys))


if __name__ == "__main__":
    main()
