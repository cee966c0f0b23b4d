"""Benchmark: the learner on the paper's systems and on user systems of our own, with the
scale of alpha chosen from the data ("auto") and with the paper authors' scale (1.0).

For each system and scale (every other setting as `settings_for` gives it, quick profile by
default): training time, the Zubov residual (mean |r|), the data RMSE, the best IoU of
{W_N < level} with the true safe DOA and W_N(0) (`evaluate`), then `certify` with the shell
form and the growth (box budget `BOXES` per search, a count, so the numbers do not depend on
the machine's load; `CELLS` grid cells, the default steps `grow.default_steps`): whether (s)
holds, its level w2 (and the level the first guided round certified, before those rounds
trained: `learner.guided_points`), the share of the true safe DOA of the neural core
{W_N <= w2} and of the region after growth, apart, and the time; and what sets w2: the
counterexample of the (s) search that bounds it, which part of (s) it breaks there (the
decrease W_N(f(x)) - W_N(x) <= -eps, g < 1 at an obstacle, or f(x) in X), W_N and
W_N(f(x)) - W_N(x) at it, and the true decrease there (`limit`). The quadratic certificate is
computed once per system. `--set key=value` changes a training setting for every system
(`--set guided_rounds=0`: the learner as it was before the guided rounds).

    .venv/bin/python benchmarks/learner.py [--profile quick] [--systems van_der_pol tests/user_systems.py:fast ...]
        [--scales auto paper] [--set guided_rounds=0 ...]

Run it alone: two torch processes on a 2-core machine slow each other down.
"""
from __future__ import annotations

import argparse
import time

import torch

from safedoa import load_system
from safedoa.certificates.certificate import conclusion_c
from safedoa.certificates.grow import Growth
from safedoa.certificates.pipeline import certify
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.learning.learner import PAPER_SCALE, Settings, data_targets, evaluate, settings_for, train
from safedoa.search.verify import Budget

SYSTEMS = ["van_der_pol", "two_machine", "power_4d", "tests/user_systems.py:fast",
           "tests/user_systems.py:slow", "tests/user_systems.py:three", "tests/user_systems.py:poly",
           "tests/user_systems.py:flow2"]
GRID = {2: 201, 3: 25, 4: 15}
CELLS = {2: 400_000, 3: 400_000, 4: 100_000}  # 3-D: 74 cells per axis (100000: 46, 89.5% of three_map)
# boxes per search: in 3-D the (s) search of a network whose W_N rises steeply at an obstacle
# needs more (three_map after 5 sampled rounds: w2 0.07 at 300000 boxes, 0.729 = its counterexample
# at 416000); `certify` allows 50 million
BOXES = {2: 300_000, 3: 2_000_000, 4: 300_000}


def limit(system, mlp, cert: dict) -> tuple:
    """Where the (s) search met the counterexample that bounds w2, which part of the
    conclusion of (s) fails there (plain float64 evaluation), W_N and W_N(f(x)) - W_N(x) there,
    and the decrease of the W that W_N learns, W_hat(f(x)) - W_hat(x) (simulated, at the
    model's scale of alpha): beside W_N's, it says whether the fit's error or the smallness of
    the true decrease is what breaks (s)."""
    x = cert["levels"]["searches"]["s"]["counterexample"]
    if x is None:
        return ("-", "none met (cap or budget)", "-", "-", "-")
    p = conclusion_c(system, mlp, x)
    broken = [name for name, bad in (("decrease", p["dW"] > -cert["eps"]), ("obstacle", p["g"] >= 1),
                                     ("f leaves X", not p["f_in_X"])) if bad]
    s = Settings.of(mlp.metadata["settings"])
    z = torch.tensor([x], dtype=torch.float64)
    w_hat = data_targets(system, s, torch.cat([z, system.f_torch(z)]))
    return (str([round(v, 3) for v in p["x"]]), " + ".join(broken) or "?", f"{p['W']:.4f}", f"{p['dW']:.2e}",
            f"{float(w_hat[1] - w_hat[0]):.2e}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=["quick", "paper"], default="quick")
    ap.add_argument("--systems", nargs="*", default=SYSTEMS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scales", nargs="*", default=["auto", "paper"], choices=["auto", "paper"])
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="training settings, for every system")
    args = ap.parse_args(argv)
    head = ("system", "scale", "alpha", "train s", "residual", "data RMSE", "best IoU", "W_N(0)", "(s)", "w2",
            "w2 before guided", "neural core %", "after growth %", "certify s", "w2 set at x", "it breaks",
            "W_N there", "dW there", "true dW there")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head), flush=True)
    for spec in args.systems:
        system = load_system(spec)
        quad = quadratic_certificate(system)
        grid = GRID[min(max(system.n, 2), 4)]
        for scale in ("auto" if k == "auto" else PAPER_SCALE for k in args.scales):
            s = settings_for(system, args.profile).replace(alpha_scale=scale).parse(args.set)
            t0 = time.perf_counter()
            mlp = train(system, s, seed=args.seed)
            t_train = time.perf_counter() - t0
            ev = evaluate(system, mlp, grid=grid)
            t0 = time.perf_counter()
            cert, _ = certify(system, mlp, grid=grid, quadratic=quad, budget=Budget(boxes=BOXES[min(max(system.n, 2), 4)]),
                              grow=Growth(cells=CELLS[min(max(system.n, 2), 4)]))
            a = cert["areas"]
            row = (system.name, "auto" if scale == "auto" else "paper (1.0)", f"{ev['alpha']:.3g}", f"{t_train:.0f}",
                   f"{ev['residual_mean']:.2e}", f"{ev['data_rmse']:.3f}", f"{ev['best_iou']:.3f}", f"{ev['W0']:+.4f}",
                   "yes" if cert["verified"] else "no", f"{cert['w2']:.4g}" if cert["verified"] else "-",
                   next((f"{r['w2']:.4g}" for r in mlp.metadata["history"] if "w2" in r), "-"),
                   f"{100 * a['neural_coverage']:.1f}" if cert["verified"] else "-",
                   f"{100 * a['certified_coverage']:.1f}", f"{time.perf_counter() - t0:.0f}", *limit(system, mlp, cert))
            print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
