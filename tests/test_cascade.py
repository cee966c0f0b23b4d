"""Nested robust invariant sets per block (safedoa.certificates.cascade): soundness of the
6-D ring by simulation, a forged set caught, uncoupled blocks giving the product, refusals."""
import dataclasses

import numpy as np
import pytest
from test_compose import ring

from safedoa.certificates import cascade, compose
from safedoa.reports.montecarlo import in_safe_doa

CELLS = 160  # per axis of each level's grid: a small budget (the default is 300)


def truth(C, x):
    P = np.zeros((C.system.n, C.system.n))
    for L, b, c in zip(compose.best_levels(C.system, C.net), C.net.blocks, C.core):
        P[np.ix_(b, b)] = L.P / c**2
    return in_safe_doa(C.system, P, 1.0, x, steps=4000)


@pytest.fixture(scope="module")
def ring6():
    return cascade.certify(ring(3), cells=CELLS, band=2, progress=False)


def test_the_six_dimensional_ring_is_certified_soundly(ring6):
    x = np.random.default_rng(3).uniform(ring6.system.lo, ring6.system.hi, (6000, 6))
    m, t = ring6.member(x), truth(ring6, x)
    assert m.sum() >= 20            # the small budget still certifies a part of the safe DOA
    assert not np.any(m & ~t)       # and nothing outside it


def test_a_forged_set_admits_points_outside_the_safe_doa(ring6):
    """Every cell of block 1's sets marked (the one with the obstacle): the game then
    certifies states that leave S or do not converge, found by simulation (the test above
    can fail)."""
    sets = [list(map(list, s)) for s in ring6.sets]
    for a, row in enumerate(sets[0]):
        sets[0][a] = [None if m is None else np.full_like(m, 255) for m in row]
    cov = [c.copy() for c in ring6.cov]
    cov[0][:] = True
    forged = dataclasses.replace(ring6, sets=tuple(tuple(map(tuple, s)) for s in sets), cov=tuple(cov))
    x = np.random.default_rng(4).uniform(ring6.system.lo, ring6.system.hi, (6000, 6))
    m = forged.member(x)
    assert np.any(m & ~truth(forged, x))


def test_uncoupled_blocks_certify_the_product_of_what_each_block_certifies_alone():
    """Two uncoupled oscillators (one with the obstacle): a state is certified exactly when
    each block's part is, the other block at the origin (the game does not couple them)."""
    s = ring(2, k=0)
    C = cascade.certify(s, cells=CELLS, progress=False)
    assert C.net.reads == ((), ())
    x = np.random.default_rng(5).uniform(s.lo, s.hi, (4000, 4))
    alone = []
    for b in C.net.blocks:
        y = np.zeros_like(x)
        y[:, list(b)] = x[:, list(b)]
        alone.append(C.member(y))
    assert 0 < alone[0].sum() < len(x) and 0 < alone[1].sum() < len(x)
    np.testing.assert_array_equal(C.member(x), alone[0] & alone[1])


def test_refusals():
    with pytest.raises(ValueError, match="sigma"):
        cascade.certify(ring(2), sigma=1.0, progress=False)
