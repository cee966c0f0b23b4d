"""Benchmark: a certificate against Monte Carlo (`safedoa.reports.montecarlo`). Uniform points of X
(a fixed seed), each simulated on its own in plain float64: prints the true safe DOA's share
of X and the certified region's share of the DOA, with 95% confidence intervals, and the
number of certified points that are not in the safe DOA (0 for a sound certificate).

    .venv/bin/python benchmarks/montecarlo.py CERT.json [--samples 200000] [--seed 0] [--steps 6000]
"""
from __future__ import annotations

import argparse
import json
import time

from safedoa.certificates.region import load_region
from safedoa.reports.montecarlo import monte_carlo


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("certificate")
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=6000)
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    mc = monte_carlo(load_region(args.certificate), args.samples, args.seed, args.steps)
    out = {"certificate": args.certificate, "samples": args.samples, "seed": args.seed,
           "true_doa_share_of_X": str(mc["true_doa"]), "certified_share_of_X": str(mc["certified"]),
           "certified_share_of_doa": str(mc["certified_of_doa"]),
           "certified_points_outside_doa": mc["certified_outside_doa"], "first_part_of_certified_points": mc["parts"],
           "seconds": round(time.perf_counter() - t0, 1)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
