"""Benchmark: the learner on the paper's systems and on user systems of our own, with the
scale of alpha chosen from the data ("auto") and with the paper authors' scale (1.0).

For each system and scale (every other setting as `settings_for` gives it, quick profile by
default): training time, the Zubov residual (mean |r|), the data RMSE, the best IoU of
{W_N < level} with the true safe DOA and W_N(0) (`evaluate`), then `certify` with the shell
form and the growth (box budget 300000 per search, a count, so the numbers do not depend on
the machine's load; `CELLS` grid cells, the default steps `grow.default_steps`): whether (s)
holds, its level w2, the neural ROA's and the certified region's share of the true safe DOA,
and its time; and what sets w2: the counterexample of the (s) search that bounds it, which
part of (s) it breaks there (the decrease W_N(f(x)) - W_N(x) <= -eps, g < 1 at an obstacle,
or f(x) in X), and W_N and W_N(f(x)) - W_N(x) at it. The quadratic certificate is computed
once per system.

    .venv/bin/python benchmarks/learner.py [--profile quick] [--systems van_der_pol tests/user_systems.py:fast ...]
        [--scales auto paper]

Run it alone: two torch processes on a 2-core machine slow each other down.
"""
from __future__ import annotations

import argparse
import time

from safedoa import load_system
from safedoa.certificate import certify, conclusion_c
from safedoa.grow import Growth
from safedoa.quadratic import quadratic_certificate
from safedoa.learner import PAPER_SCALE, evaluate, settings_for, train
from safedoa.verify import Budget

SYSTEMS = ["van_der_pol", "two_machine", "power_4d", "tests/user_systems.py:fast",
           "tests/user_systems.py:slow", "tests/user_systems.py:three", "tests/user_systems.py:poly",
           "tests/user_systems.py:flow2"]
GRID = {2: 201, 3: 25, 4: 15}
CELLS = {2: 400_000, 3: 400_000, 4: 100_000}  # 3-D: 74 cells per axis (100000: 46, 89.5% of three_map)


def limit(system, mlp, cert: dict) -> tuple:
    """Where the (s) search met the counterexample that bounds w2, which part of the
    conclusion of (s) fails there (plain float64 evaluation), and W_N, W_N(f(x)) - W_N(x)."""
    x = cert["levels"]["searches"]["s"]["counterexample"]
    if x is None:
        return ("-", "none met (cap or budget)", "-", "-")
    p = conclusion_c(system, mlp, x)
    broken = [name for name, bad in (("decrease", p["dW"] > -cert["eps"]), ("obstacle", p["g"] >= 1),
                                     ("f leaves X", not p["f_in_X"])) if bad]
    return (str([round(v, 3) for v in p["x"]]), " + ".join(broken) or "?", f"{p['W']:.4f}", f"{p['dW']:.2e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=["quick", "paper"], default="quick")
    ap.add_argument("--systems", nargs="*", default=SYSTEMS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scales", nargs="*", default=["auto", "paper"], choices=["auto", "paper"])
    args = ap.parse_args(argv)
    head = ("system", "scale", "alpha", "train s", "residual", "data RMSE", "best IoU", "W_N(0)", "(s)", "w2",
            "neural %", "certified %", "certify s", "w2 set at x", "it breaks", "W_N there", "dW there")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head), flush=True)
    for spec in args.systems:
        system = load_system(spec)
        quad = quadratic_certificate(system)
        grid = GRID[min(max(system.n, 2), 4)]
        for scale in ("auto" if k == "auto" else PAPER_SCALE for k in args.scales):
            s = settings_for(system, args.profile).replace(alpha_scale=scale)
            t0 = time.perf_counter()
            mlp = train(system, s, seed=args.seed)
            t_train = time.perf_counter() - t0
            ev = evaluate(system, mlp, grid=grid)
            t0 = time.perf_counter()
            cert, _ = certify(system, mlp, grid=grid, quadratic=quad, budget=Budget(boxes=300_000),
                              grow=Growth(cells=CELLS[min(max(system.n, 2), 4)]))
            a = cert["areas"]
            row = (system.name, "auto" if scale == "auto" else "paper (1.0)", f"{ev['alpha']:.3g}", f"{t_train:.0f}",
                   f"{ev['residual_mean']:.2e}", f"{ev['data_rmse']:.3f}", f"{ev['best_iou']:.3f}", f"{ev['W0']:+.4f}",
                   "yes" if cert["verified"] else "no", f"{cert['w2']:.4g}" if cert["verified"] else "-",
                   f"{100 * a['neural_coverage']:.1f}" if cert["verified"] else "-",
                   f"{100 * a['certified_coverage']:.1f}", f"{time.perf_counter() - t0:.0f}", *limit(system, mlp, cert))
            print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
