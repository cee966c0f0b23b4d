"""Nested robust invariant sets per block (safedoa.certificates.cascade): soundness of the
6-D ring by simulation, a forged set caught, uncoupled blocks giving the product, refusals."""
import dataclasses

import numpy as np
import pytest

from safedoa.certificates import cascade
from safedoa.problem.systems import oscillator_ring as ring
from safedoa.reports.montecarlo import in_safe_doa

CELLS = 160  # per axis of each level's grid: a small budget (the default is 300)


def truth(C, x):
    return in_safe_doa(C.system, *C.core_quadratic(), x, steps=4000)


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


@pytest.mark.parametrize("d", [1, 2, 3])
def test_coverage_of_boxes_by_cells_is_that_of_enumerating_the_cells(d):
    """The summed-area lookup (2^d corners) against every cell a box meets, boxes ending on
    cell faces among them; a box leaving the grid is never covered."""
    rng = np.random.default_rng(d)
    grid = cascade.CellGrid(np.full(d, -1.0), np.full(d, 2.0), 7)
    mask = rng.random(7**d) < 0.8
    e = grid.edges
    L = rng.uniform(-1.2, 2.2, (500, d))
    L[:100] = np.stack([e[t][rng.integers(0, 8, 100)] for t in range(d)], 1)   # on faces
    U = L + rng.uniform(0, 1.2, (500, d))
    i0, i1, inside = grid.ranges(L, U)
    got = grid.covered(mask, i0, i1, inside)
    clo, chi = grid.cells()
    for k in range(len(L)):
        meets = np.all((clo < U[k]) & (chi > L[k]), 1)  # the cells the box's interior meets
        want = bool(np.all((L[k] >= -1) & (U[k] <= 2))) and bool(mask[meets].all())
        assert got[k] == want
        if got[k]:  # covered: every point of the box lies in a marked (closed) cell
            p = rng.uniform(L[k], U[k], (20, d))
            assert np.all(mask[grid.find(p)])
