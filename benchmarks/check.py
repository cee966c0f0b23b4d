"""Time `safedoa check` (the independent re-validation) on certificates: leaves, grown cells and
seconds per certificate, on one torch thread, with the time split into reading the certificate
(its statement rebuilt and its digest, hashes and claims checked), the quadratic core's (q),
the other conditions' leaves and the grown cells.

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
    import safedoa.check as check

    print(f"{'certificate':40s} {'valid':>5s} {'leaves':>8s} {'cells':>7s} {'read s':>7s} {'(q) s':>6s} "
          f"{'leaves s':>9s} {'cells s':>8s} {'total s':>8s}")
    for path in args.certificates:
        spent = {"read": 0.0, "q": 0.0, "leaves": 0.0, "cells": 0.0}
        real = {name: getattr(check, name) for name in
                ("read_certificate", "check_condition", "quadratic_core", "check_cells")}

        def timed(name, key):
            def run(*a, **k):
                t = time.perf_counter()
                try:
                    return real[name](*a, **k)
                finally:  # (q): the leaves whose conclusion is the decrease of V_P, and the closed form
                    which = key(a) if callable(key) else key
                    spent[which] += time.perf_counter() - t
            return run
        keys = {"read_certificate": "read", "quadratic_core": "q", "check_cells": "cells",
                "check_condition": lambda a: "q" if a[2][0][0] == "dV" else "leaves"}
        for name, key in keys.items():
            setattr(check, name, timed(name, key))
        t0 = time.perf_counter()
        try:
            r = check.check_certificate(path)
        finally:
            for name, fn in real.items():
                setattr(check, name, fn)
        total = time.perf_counter() - t0
        leaves = sum(c["leaves"] for c in r["conditions"].values())
        cells = r.get("cells", {}).get("cells", 0)
        print(f"{path[-40:]:40s} {str(r['valid']):>5s} {leaves:8d} {cells:7d} {spent['read']:7.2f} {spent['q']:6.2f} "
              f"{spent['leaves']:9.1f} {spent['cells']:8.1f} {total:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
