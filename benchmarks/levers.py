"""Benchmark: training levers for the neural core on user systems. For each system and each
variant of the quick profile's settings (a JSON object of `Settings` changes per variant
name): training time, the best IoU of {W_N < level} with the true safe DOA, W_N(0), and the
shell form's certified level w2 with the neural core's share of the true safe DOA (grid 201
per axis, 300000 boxes per search: a count), without growth; and what sets w2
(`learner.py`'s `limit`: the counterexample, the part of (s) it breaks, W_N and its decrease).

    .venv/bin/python benchmarks/levers.py --systems tests/user_systems.py:poly tests/user_systems.py:flow2 \\
        --variants '{"today": {}, "decrease": {"decrease_weight": 0.01, "refine_rounds": 5, "refine_weight": 0.1}}'

Run it alone: two torch processes on a 2-core machine slow each other down.
"""
from __future__ import annotations

import argparse
import json
import time

from learner import limit  # benchmarks/learner.py

from safedoa import load_system
from safedoa.certificates.pipeline import certify
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.learning.learner import evaluate, settings_for, train
from safedoa.search.verify import Budget


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", nargs="+", required=True)
    ap.add_argument("--variants", required=True, help="JSON: {name: {setting: value, ...}, ...}")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--grid", type=int, default=201)
    args = ap.parse_args(argv)
    variants = json.loads(args.variants)
    head = ("system", "variant", "train s", "best IoU", "W_N(0)", "w2", "neural %", "w2 set at x", "it breaks",
            "W_N there", "dW there", "true dW there")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head), flush=True)
    for spec in args.systems:
        system = load_system(spec)
        quad = quadratic_certificate(system)
        for name, changes in variants.items():
            s = settings_for(system, "quick").replace(**changes)
            t0 = time.perf_counter()
            mlp = train(system, s, seed=args.seed, progress=False)
            t_train = time.perf_counter() - t0
            ev = evaluate(system, mlp, grid=args.grid)
            cert, _ = certify(system, mlp, grid=args.grid, quadratic=quad, budget=Budget(boxes=300_000))
            row = (system.name, name, f"{t_train:.0f}", f"{ev['best_iou']:.3f}", f"{ev['W0']:+.4f}",
                   f"{cert['w2']:.4g}" if cert["verified"] else "-",
                   f"{100 * cert['areas']['neural_coverage']:.1f}" if cert["verified"] else "-", *limit(system, mlp, cert))
            print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
