"""Time `safedoa check` (the independent re-validation) on certificates: leaves, grown cells and
seconds per certificate, on one torch thread, with the time split into the conditions' leaves
and the grown cells.

    .venv/bin/python benchmarks/check.py book/artifacts/*-quick.json [more.json ...]

Certificates of the user systems, as tests/test_user_systems.py makes them:

    .venv/bin/safedoa train tests/user_systems.py:slow --out slow.npz
    .venv/bin/safedoa certify tests/user_systems.py:slow --model slow.npz --cells 40000 --out slow.json
    .venv/bin/python benchmarks/check.py slow.json
"""
import argparse
import sys
import time

import torch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("certificates", nargs="+")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    import safedoa.checker as check

    print(f"{'certificate':44s} {'valid':>5s} {'leaves':>8s} {'cells':>7s} {'leaves s':>9s} {'cells s':>8s} {'total s':>8s}")
    for path in args.certificates:
        spent = {"cells": 0.0}
        real = check.check_cells

        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return real(*a, **k)
            finally:
                spent["cells"] += time.perf_counter() - t
        check.check_cells = timed
        t0 = time.perf_counter()
        try:
            r = check.check_certificate(path)
        finally:
            check.check_cells = real
        total = time.perf_counter() - t0
        leaves = sum(c["leaves"] for c in r["conditions"].values())
        cells = r.get("cells", {}).get("cells", 0)
        print(f"{path[-44:]:44s} {str(r['valid']):>5s} {leaves:8d} {cells:7d} {total - spent['cells']:9.1f} "
              f"{spent['cells']:8.1f} {total:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
