"""Compositional certificates of coupled-oscillator rings (safedoa.certificates.compose and
safedoa.certificates.cascade), defaults: the time, the true safe DOA by Monte Carlo and the certified share of it, and the
soundness count (certified points whose simulation leaves S or does not converge).

    python benchmarks/compose.py [BLOCKS ...] [--workers N ...]

BLOCKS default to 3 5 10 (6-D, 10-D, 20-D). With --workers, each ring is certified again
with its blocks' tables on a local Dask cluster of N single-threaded workers (0: in this
process), and the tables are compared with the one-process ones. Run it alone: two torch
processes on a 2-core machine slow each other down.
"""
import argparse
import contextlib
import time

import numpy as np

from safedoa.certificates import cascade, compose
from safedoa.problem.systems import oscillator_ring as ring
from safedoa.reports.montecarlo import in_safe_doa
from safedoa.search.cluster import Cluster


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("blocks", nargs="*", type=int, default=[3, 5, 10])
    ap.add_argument("--workers", nargs="*", type=int, default=[0], help="local Dask workers per run (0: one process)")
    args = ap.parse_args(argv)
    for p in args.blocks:
        s = ring(p)
        first = None
        for n in args.workers:
            with (Cluster.start(workers=n) if n else contextlib.nullcontext()) as cluster:
                t = time.perf_counter()
                C = compose.certify(s, cluster=cluster)
                seconds = time.perf_counter() - t
            where = f"{n} workers" if n else "one process"
            same = "" if first is None else \
                f"; tables equal to the first run's: {all(np.array_equal(a, b) for a, b in zip(first.table, C.table))}"
            print(f"{s.name}, {where}: certify {seconds:.1f} s "
                  f"({', '.join(f'{k} {v:.1f} s' for k, v in C.seconds.items())}){same}", flush=True)
            first = first or C
        C = first
        x = np.random.default_rng(0).uniform(s.lo, s.hi, (20000, s.n))
        P, c = C.core_quadratic()
        truth = in_safe_doa(s, P, c, x, steps=4000)
        m = C.member(x)
        share = (m & truth).sum() / max(1, truth.sum())
        print(f"{s.name}: {C.net.record()['reads']} (blocks read); safe DOA {truth.mean():.2%} of X; certified "
              f"{m.sum()} of 20000 points, {share:.2%} of the safe DOA; certified outside it {(m & ~truth).sum()}; "
              f"core radii {np.round(C.core, 3).tolist()}, lambda {C.lam:.6f}", flush=True)
        first = None
        for n in args.workers:
            with (Cluster.start(workers=n) if n else contextlib.nullcontext()) as cluster:
                t = time.perf_counter()
                K = cascade.certify(s, cluster=cluster, progress=False)
                seconds = time.perf_counter() - t
            where = f"{n} workers" if n else "one process"
            same = "" if first is None else f"; sets and hand-overs equal to the first run's: {_same(first, K)}"
            print(f"{s.name}, nested invariant sets (cascade), {where}: certify {seconds:.1f} s "
                  f"({', '.join(f'{k} {v:.1f} s' for k, v in K.seconds.items())}), L {K.L}{same}", flush=True)
            first = first or K
        m = first.member(x)
        print(f"{s.name}, cascade: certified {m.sum()} of 20000 points, {(m & truth).sum() / max(1, truth.sum()):.2%} "
              f"of the safe DOA; certified outside it {(m & ~truth).sum()}", flush=True)


def _same(a, b) -> bool:
    sets = all(np.array_equal(u, v) for sa, sb in zip(a.sets, b.sets) for ru, rv in zip(sa, sb)
               for u, v in zip(ru, rv) if u is not None)
    return sets and all(np.array_equal(u, v) for u, v in zip(a.cov, b.cov))

if __name__ == "__main__":
    main()
