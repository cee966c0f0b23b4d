"""Benchmark: what a user's first command gives, `safedoa certify SYSTEM --out C.json` with no
other option (the quick profile's training, the dimension's budgets and growth grid).

For each system (with and without its Lyapunov candidate, `--no-lyapunov`, where it has one):
the wall time of the whole command (a new process), its stage times, what stopped the neural
level search, the certified share of the safe DOA by Monte Carlo (`safedoa.reports.montecarlo`,
--samples points, 95% interval) with the certified points outside the DOA (0 for a sound
certificate), and the wall time and verdict of `safedoa check` on it. One JSON line per run,
then a table.

    .venv/bin/python benchmarks/defaults.py [--systems power_4d tests/user_systems.py:duffing4 ...]
        [--samples K] [--out DIR]

Run it alone: two torch processes on a 2-core machine slow each other down many times over.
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

SYSTEMS = ["power_4d", "tests/user_systems.py:duffing4"]


def _run(args: list) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "safedoa", *args], capture_output=True, text=True)
    return time.perf_counter() - start, p


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--systems", nargs="*", default=SYSTEMS)
    ap.add_argument("--samples", type=int, default=50_000, help="Monte Carlo points")
    ap.add_argument("--out", default="benchmarks/out/defaults", help="folder for the certificates")
    args = ap.parse_args(argv)
    from safedoa import load_system
    from safedoa.certificates.region import load_region
    from safedoa.reports.montecarlo import monte_carlo

    print(f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    rows = []
    for spec in args.systems:
        system = load_system(spec)
        for extra in ([[], ["--no-lyapunov"]] if system.lyapunov is not None else [[]]):
            name = system.name + ("-no-lyapunov" if extra else "")
            out = Path(args.out) / f"{name}.json"
            for old in Path(args.out).glob(f"{name}.*"):  # a fresh run: train and certify again
                old.unlink()
            wall, p = _run(["certify", spec, "--out", str(out), "--json", *extra])
            if not out.is_file():
                print(f"{name}: certify wrote nothing (exit {p.returncode}): {p.stderr[-2000:]}", file=sys.stderr)
                continue
            cert = json.loads(out.read_text())
            s = cert["levels"]["searches"]["s"]
            check_wall, c = _run(["check", str(out)])
            mc = monte_carlo(load_region(out), args.samples)
            row = {"system": name, "n": system.n, "certify_wall_s": round(wall, 1),
                   "stages_s": {k: round(v, 1) for k, v in cert["times"].items()},
                   "search_rule": cert["request"]["budget"]["rule"], "search_stop": s["stop"], "search_boxes": s["boxes"],
                   "lyapunov_level": cert.get("lyapunov", {}).get("level"), "grown_cells": cert["growth"]["grown_cells"],
                   "grid": cert["growth"]["shape"], "mc_true_doa_of_X": str(mc["true_doa"]),
                   "mc_certified_of_doa": str(mc["certified_of_doa"]), "mc_certified_share": mc["certified_of_doa"].p,
                   "mc_certified_outside_doa": mc["certified_outside_doa"],
                   "check_valid": c.returncode == 0, "check_wall_s": round(check_wall, 1)}
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"{'system':28s}{'certify [s]':>12s}{'share of DOA':>22s}{'outside':>9s}{'check [s]':>11s}  check")
    for r in rows:
        print(f"{r['system']:28s}{r['certify_wall_s']:12.1f}{r['mc_certified_of_doa']:>22s}"
              f"{r['mc_certified_outside_doa']:9d}{r['check_wall_s']:11.1f}  {'valid' if r['check_valid'] else 'INVALID'}")


if __name__ == "__main__":
    main()
