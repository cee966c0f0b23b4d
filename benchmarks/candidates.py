"""Benchmark: automatic Lyapunov candidates as growth cores, for systems written without one.

A candidate is a polynomial L (monomials of degree 2 to --degree) fitted by least squares on
--fit-points uniform points of X, those of the safe DOA whose simulated V (Zubov's, alpha =
dt |x|^2, `values.ValueFunctions`) lies below its --quantile quantile:

- "fit V": L(x) ~ V(x), relative errors;
- "fit Bellman": L(f(x)) - L(x) ~ -gamma(x) alpha(x), the one-step decrease V itself has
  (relative errors), with L(x) ~ V(x) weighted 0.1 beside it.

Each candidate, and none, is certified as the system's `lyapunov` with no network
(`certify --no-network`): the quadratic core, the largest level of L that (L) proves
(`safedoa.certificates.lyapunov`: a candidate is kept only where it is proved) and the growth from both,
with the default budgets and growth. Printed per system and candidate: the level of (L), the
share of the safe DOA in the cores and after growth (Monte Carlo, --samples points), the
certified points outside the DOA, the grown cells and the time.

    .venv/bin/python benchmarks/candidates.py [--systems tests/user_systems.py:duffing4 ...]

Run it alone: two torch processes on a 2-core machine slow each other down.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import tempfile
import time
from pathlib import Path

import numpy as np
import sympy as sp
import torch

from safedoa import load_system
from safedoa.certificates.certfile import write_certificate
from safedoa.certificates.grow import Growth
from safedoa.certificates.pipeline import certify
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.certificates.region import load_region
from safedoa.reports.montecarlo import monte_carlo
from safedoa.truth.values import ValueFunctions

SYSTEMS = ["tests/user_systems.py:duffing4", "power_4d"]


def monomials(n: int, degree: int) -> list:
    return [m for d in range(2, degree + 1) for m in itertools.combinations_with_replacement(range(n), d)]


def features(x: np.ndarray, mons: list) -> np.ndarray:
    return np.stack([np.prod(x[:, list(m)], axis=1) for m in mons], 1)


def fitted(system, how: str, degree: int, points: int, quantile: float, seed: int = 0) -> sp.Expr:
    """The least-squares candidate `how` ("fit V" or "fit Bellman"), coefficients to 6 digits."""
    x = system.lo + (system.hi - system.lo) * np.random.default_rng(seed).random((points, system.n))
    values, xt = ValueFunctions(system), torch.from_numpy(x)
    V, ga = values.simulate(xt).V.numpy(), values.gamma_alpha(xt).numpy()
    doa = np.isfinite(V)
    keep = doa & (V <= np.quantile(V[doa], quantile))
    mons = monomials(system.n, degree)
    Ax, V, ga = features(x[keep], mons), V[keep], ga[keep]
    rows, rhs = Ax / (1 + V)[:, None], V / (1 + V)
    if how == "fit Bellman":
        Af = features(system.f_torch(xt[torch.from_numpy(keep)]).numpy(), mons)
        w = 1 / (1e-3 + ga)
        rows, rhs = np.vstack([(Af - Ax) * w[:, None], 0.1 * rows]), np.concatenate([-ga * w, 0.1 * rhs])
    coef = np.linalg.lstsq(rows, rhs, rcond=None)[0]
    s = system.states
    return sum(sp.Float(float(f"{c:.6g}")) * sp.Mul(*[s[i] for i in m]) for c, m in zip(coef, mons))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", nargs="+", default=SYSTEMS)
    ap.add_argument("--degree", type=int, default=4)
    ap.add_argument("--fit-points", type=int, default=20_000)
    ap.add_argument("--quantile", type=float, default=0.7)
    ap.add_argument("--samples", type=int, default=50_000, help="Monte Carlo points")
    args = ap.parse_args(argv)
    head = ("system", "candidate", "level of (L)", "cores % of DOA", "grown % of DOA", "outside DOA", "grown cells",
            "fit s", "certify s")
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head), flush=True)
    for spec in args.systems:
        system = load_system(spec)
        q = quadratic_certificate(system)
        for how in ("none", "fit V", "fit Bellman"):
            t0 = time.perf_counter()
            L = None if how == "none" else fitted(system, how, args.degree, args.fit_points, args.quantile)
            t1 = time.perf_counter()
            cert, leaves = certify(dataclasses.replace(system, lyapunov=L), None, grid=15, quadratic=q, grow=Growth())
            t2 = time.perf_counter()
            with tempfile.TemporaryDirectory() as tmp:
                mc = monte_carlo(load_region(write_certificate(cert, leaves, Path(tmp) / "c.json")), args.samples)
            cores = sum(k for part, k in mc["parts"].items() if part != "grown cell")
            level = cert.get("lyapunov", {}).get("level")
            row = (system.name, how, "-" if level is None else f"{level:.4g}",
                   f"{100 * cores / mc['true_doa'].k:.1f}", str(mc["certified_of_doa"]),
                   str(mc["certified_outside_doa"]), str(cert["growth"]["grown_cells"]), f"{t1 - t0:.0f}",
                   f"{t2 - t1:.0f}")
            print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
