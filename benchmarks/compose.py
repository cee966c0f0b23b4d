"""Compositional certificates of coupled-oscillator rings (safedoa.certificates.compose),
defaults: the time, the true safe DOA by Monte Carlo and the certified share of it, and the
soundness count (certified points whose simulation leaves S or does not converge).

    python benchmarks/compose.py [BLOCKS ...]     (default: 3 5 10, i.e. 6-D, 10-D, 20-D)
"""
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_compose import ring  # noqa: E402

from safedoa.certificates import compose  # noqa: E402
from safedoa.reports.montecarlo import in_safe_doa  # noqa: E402


def main(blocks):
    for p in blocks:
        s = ring(p)
        t = time.perf_counter()
        C = compose.certify(s)
        seconds = time.perf_counter() - t
        x = np.random.default_rng(0).uniform(s.lo, s.hi, (20000, s.n))
        P, c = C.core_quadratic()
        truth = in_safe_doa(s, P, c, x, steps=4000)
        m = C.member(x)
        share = (m & truth).sum() / max(1, truth.sum())
        print(f"{s.name}: certify {seconds:.1f} s ({', '.join(f'{k} {v:.1f} s' for k, v in C.seconds.items())}); "
              f"safe DOA {truth.mean():.2%} of X; certified {m.sum()} of 20000 points, {share:.2%} of the safe DOA; "
              f"certified outside it {(m & ~truth).sum()}; core radii {np.round(C.core, 3).tolist()}, lambda {C.lam:.6f}")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [3, 5, 10])
