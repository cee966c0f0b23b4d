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
        C = _runs(s, "quadratic levels (compose)", compose.certify, args.workers,
                  lambda a, b: all(np.array_equal(u, v) for u, v in zip(a.table, b.table)))
        x = np.random.default_rng(0).uniform(s.lo, s.hi, (20000, s.n))
        truth = in_safe_doa(s, *C.core_quadratic(), x, steps=4000)
        print(f"{s.name}: {C.net.record()['reads']} (blocks read); safe DOA {truth.mean():.2%} of X; "
              f"core radii {np.round(C.core, 3).tolist()}, lambda {C.lam:.6f}", flush=True)
        K = _runs(s, "nested invariant sets (cascade)", cascade.certify, args.workers, _same)
        for name, cert in [("compose", C), ("cascade", K)]:
            m = cert.member(x)
            print(f"{s.name}, {name}: certified {m.sum()} of 20000 points, "
                  f"{(m & truth).sum() / max(1, truth.sum()):.2%} of the safe DOA; certified outside it "
                  f"{(m & ~truth).sum()}", flush=True)


def _runs(s, label: str, certify, workers: list, same):
    """certify(s) once per number of workers (0: in this process), timed; each run's numbers
    compared with the first's by same(first, run). Returns the first."""
    first = None
    for n in workers:
        with (Cluster.start(workers=n) if n else contextlib.nullcontext()) as cluster:
            t = time.perf_counter()
            cert = certify(s, cluster=cluster, progress=False)
            seconds = time.perf_counter() - t
        where = f"{n} workers" if n else "one process"
        equal = "" if first is None else f"; the same numbers as the first run's: {same(first, cert)}"
        print(f"{s.name}, {label}, {where}: certify {seconds:.1f} s "
              f"({', '.join(f'{k} {v:.1f} s' for k, v in cert.seconds.items())}){equal}", flush=True)
        first = first or cert
    return first


def _same(a, b) -> bool:
    """The cascades' sets and hand-overs are equal."""
    sets = all(np.array_equal(u, v) for sa, sb in zip(a.sets, b.sets) for ru, rv in zip(sa, sb)
               for u, v in zip(ru, rv) if u is not None)
    return sets and all(np.array_equal(u, v) for u, v in zip(a.cov, b.cov))

if __name__ == "__main__":
    main()
