"""Benchmark: the direct level search alone and beside busy cores.

Runs `safedoa levels van_der_pol --weights ../shared/reference/van_der_pol.npz --c2 11.14`
(process start included) alone and beside 1 and 2 busy-looping Python processes, for the
default environment (`--threads auto`: one thread per core free at the start) and for each
`--env NAME=VALUE` variant, and prints the median of `--repeat` runs and the slowdowns
against the first load. Before the thread fix the default was torch's, one thread per core:
`--env SAFEDOA_THREADS=2` on 2 cores.

    .venv/bin/python benchmarks/contention.py [--env SAFEDOA_THREADS=2] [--env OMP_WAIT_POLICY=PASSIVE]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd, env, busy: int) -> float:
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        start = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        return time.perf_counter() - start
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=str(ROOT.parent / "shared" / "reference" / "van_der_pol.npz"))
    ap.add_argument("--busy", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--env", action="append", default=[], metavar="NAME=VALUE", help="a variant (repeatable)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per cell; the median is printed")
    args = ap.parse_args(argv)
    cmd = [sys.executable, "-m", "safedoa", "levels", "van_der_pol", "--weights", args.weights, "--c2", "11.14", "--json"]
    variants = [("default", {})] + [(e, dict([e.split("=", 1)])) for e in args.env]
    for name, extra in variants:
        env = os.environ | extra
        times = {b: statistics.median(timed(cmd, env, b) for _ in range(args.repeat)) for b in args.busy}
        base = times[args.busy[0]]
        print(f"{name:28s}" + "".join(f"  busy {b}: {t:6.1f} s ({t / base:4.1f}x)" for b, t in times.items()), flush=True)


if __name__ == "__main__":
    main()
