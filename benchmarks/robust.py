"""Benchmark: certified robust safe regions under bounded disturbances (the paper's future work,
Section XII), against the outer estimate of the robust safe DOA.

For each system and disturbance interval, `safedoa.certificates.pipeline.certify` as `safedoa certify`
runs it: the quadratic certificate with disturbances (P common to all theta, c1 from the worst
case, c2 on X x Theta), with --learn the network trained on the robust Zubov equation with the
defaults (`learner.settings_for`, quick profile) and its core proved by (s) on X x Theta, and
the growth with a fresh theta at every step; the certificate written and re-proved from the
file by `safedoa check`'s code. Then uniform points of X (seed 0) against the adversaries of
`safedoa.truth.robust.outer_estimate` over --steps steps (with a network, the value-guided one on
it too): the share of X no adversary breaks (an over-approximation of D_Theta), the certified
share of it (a lower bound of the true share), the certified points some adversary breaks
(0 for a sound region), and the nominal safe DOA's share beside it (delta = 0). With --learn
also the network's robust Zubov residual (`learner.evaluate`, grid 101, sup over 11 values of
each disturbance) and the share of its core {W_N <= w2}. One JSON line per case, then a table.

    .venv/bin/python benchmarks/robust.py [--deltas 0 0.1 0.2 0.3] [--cells N] [--samples K] [--steps M]
        [--learn] [--certified K] [--value van_der_pol_mu=MODEL.npz two_machine_damping=MODEL.npz]

--certified K adds K uniform points of the certified region, each run against every adversary
for --steps steps (soundness: none should break).

--value adds the value-guided adversary (theta maximising W(f(x, theta))) for a system, with
W a network given (for example chapter 6's and 7's quick networks of the nominal systems).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from safedoa.certificates.certfile import write_certificate
from safedoa.certificates.grow import Growth
from safedoa.certificates.pipeline import certify
from safedoa.certificates.region import load_region
from safedoa.check import check_certificate
from safedoa.learning.learner import evaluate, settings_for, train
from safedoa.problem.systems import two_machine_damping, van_der_pol_mu
from safedoa.truth.robust import outer_estimate


def certified_points(region, k: int, seed: int = 7) -> np.ndarray:
    """k uniform points of the certified region (rejection from uniform points of X)."""
    s, rng, pts = region.system, np.random.default_rng(seed), []
    while sum(map(len, pts)) < k:
        x = s.lo + (s.hi - s.lo) * rng.random((200_000, s.n))
        pts.append(x[region.contains(x)[0]])
    return np.concatenate(pts)[:k]


def case(system, cells, samples, steps, folder: Path, learn: bool = False, W=None, sound: int = 0) -> dict:
    t0 = time.perf_counter()
    stem = f"{system.name}-{system.Theta[0][0]:g}"
    model = folder / f"{stem}.npz"
    mlp = train(system, settings_for(system), out=model, progress=False) if learn else None
    t1 = time.perf_counter()
    cert, leaves = certify(system, mlp, model_file=learn and str(model), grow=Growth(cells=cells), grid=41)
    path = write_certificate(cert, leaves, folder / f"{stem}.json")
    t2 = time.perf_counter()
    valid = check_certificate(path)["valid"]
    t3 = time.perf_counter()
    x = system.lo + (system.hi - system.lo) * np.random.default_rng(0).random((samples, system.n))
    out = outer_estimate(system, x, steps=steps, P=np.array(cert["P"]), W=W or mlp)
    region = load_region(path)
    parts = region.parts(x)
    certified = np.logical_or.reduce(list(parts.values()))
    kept = ~out.broken
    share = lambda m: float((m & kept).sum() / kept.sum())  # noqa: E731
    row = {"system": system.name, "Theta": [[str(s), lo, hi] for s, lo, hi in system.disturbances],
           "c1": cert["c1"], "c2": cert["c2_quadratic"], "w2": cert["w2"], "verified": cert["verified"],
           "grown_cells": cert["growth"]["grown_cells"], "check": valid,
           "outer_share_of_X": float(kept.mean()), "certified_of_outer": share(certified),
           "quadratic_of_outer": share(parts["quadratic"]), "neural_of_outer": share(parts.get("neural", kept & False)),
           "certified_broken": int((certified & out.broken).sum()), "undecided": int(out.undecided.sum()),
           "adversaries": list(out.adversaries),
           "times": cert["times"] | {"train_s": t1 - t0, "certify_s": t2 - t1, "check_s": t3 - t2,
                                     "adversaries_s": time.perf_counter() - t3}}
    if sound:  # soundness: points of the certified region, against every adversary
        y = certified_points(region, sound)
        broken = outer_estimate(system, y, steps=steps, P=np.array(cert["P"]), W=W or mlp)
        row |= {"certified_points": len(y), "certified_points_broken": int(broken.broken.sum()),
                "certified_points_broken_by": broken.counts}
    if learn:
        e = evaluate(system, mlp, grid=101)
        row |= {"residual_mean": e["residual_mean"], "residual_max": e["residual_max"], "best_iou": e["best_iou"]}
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deltas", type=float, nargs="*", default=[0.0, 0.1, 0.2, 0.3],
                    help="Van der Pol's damping in [1 - delta, 1 + delta]")
    ap.add_argument("--cells", type=int, default=None, help="growth cells (default: the dimension's)")
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--steps", type=int, default=20000, help="steps of each adversary")
    ap.add_argument("--certified", type=int, default=0,
                    help="also this many uniform points of the certified region against every adversary")
    ap.add_argument("--learn", action="store_true",
                    help="train the network on the robust Zubov equation (the defaults) and certify its core too")
    ap.add_argument("--value", nargs="*", default=[], metavar="SYSTEM=MODEL",
                    help="a network for the value-guided adversary of SYSTEM (its name)")
    args = ap.parse_args(argv)
    from safedoa.enclosures.network import load_model

    values = {}
    for item in args.value:
        name, _, path = item.partition("=")
        values[name] = load_model(path, 2)
    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")
    systems = [van_der_pol_mu(d) for d in args.deltas] + [two_machine_damping(0.4, 0.6)]
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for s in systems:
            r = case(s, args.cells, args.samples, args.steps, Path(folder), args.learn, values.get(s.name),
                     args.certified)
            print(json.dumps(r), flush=True)
            rows.append(r)
    head = ("system", "Theta", "c2", "w2", "outer share of X", "certified of outer", "neural of outer",
            "quadratic of outer", "certified broken", "check", "train s", "certify s", "adversaries s")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        t = r["times"]
        cells = (r["system"], ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, lo, hi in r["Theta"]), f"{r['c2']:.3f}",
                 f"{r['w2']:.3f}" if r["verified"] else "-",
                 f"{100 * r['outer_share_of_X']:.1f}%", f"{100 * r['certified_of_outer']:.1f}%",
                 f"{100 * r['neural_of_outer']:.1f}%", f"{100 * r['quadratic_of_outer']:.1f}%",
                 str(r["certified_broken"]), "valid" if r["check"] else "REFUSED",
                 f"{t['train_s']:.0f}", f"{t['certify_s']:.0f}", f"{t['adversaries_s']:.0f}")
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
