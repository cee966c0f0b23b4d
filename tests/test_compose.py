"""Compositional certificates (safedoa.certificates.compose): the interconnection graph, the
known answers (a linear network's gains and core, uncoupled blocks), soundness on a nonlinear
ring by simulation, and the refusals."""
import dataclasses

import numpy as np
import pytest
import sympy as sp

from safedoa import System
from safedoa.certificates import compose
from safedoa.problem.systems import InvalidSystem
from safedoa.problem.systems import oscillator_ring as ring
from safedoa.reports.montecarlo import in_safe_doa


@pytest.fixture(scope="module")
def ring6():
    return compose.certify(ring(3), own_bins=200, nb_bins=12, cells=256, progress=False)


def test_the_interconnection_graph_is_read_from_f_and_printed():
    net = compose.interconnection(ring(4))
    assert net.reads == ((1, 3), (0, 2), (1, 3), (0, 2))
    assert str(net).splitlines()[0] == "block 1 (x1 y1) reads blocks 2, 4"
    assert net.record() == {"blocks": [["x1", "y1"], ["x2", "y2"], ["x3", "y3"], ["x4", "y4"]],
                            "reads": [[2, 4], [1, 3], [2, 4], [1, 3]]}


def test_a_linear_network_has_its_exact_gains_and_its_whole_weighted_box_as_core():
    s = ring(3, cubic=0, obstacle=False)
    C = compose.certify(s, own_bins=24, nb_bins=4, cells=64, progress=False)
    M = compose.gains(s, C.net, list(C.local), None)
    for i, bi in enumerate(C.net.blocks):
        for j, bj in enumerate(C.net.blocks):
            Li, Lj = np.linalg.cholesky(C.local[i].P), np.linalg.cholesky(C.local[j].P)
            exact = np.linalg.norm(Li.T @ s.A[np.ix_(bi, bj)] @ np.linalg.inv(Lj.T), 2)
            assert M[i, j] == pytest.approx(exact, rel=1e-8, abs=1e-12)
    # the Jacobian is constant: the core's gains hold on any box, and the core fills X's room
    assert np.max(C.core / [L.rmax for L in C.local]) == pytest.approx(1.0)
    assert C.lam == pytest.approx(float(np.max(M @ (C.core / C.core.max()) / (C.core / C.core.max()))), rel=1e-9)
    rng = np.random.default_rng(1)
    x = rng.uniform(s.lo, s.hi, (4000, s.n))
    assert np.all(C.member(x) >= np.all(C.radii(x) <= C.core, 1))


def test_uncoupled_blocks_certify_the_product_of_the_local_regions():
    """Three uncoupled oscillators: the network's region is the product of what each block
    certifies alone (the same tables; the chains do not interact)."""
    s = ring(3, k=0)
    C = compose.certify(s, own_bins=200, nb_bins=4, cells=256, progress=False)
    assert C.net.reads == ((), (), ())
    rng = np.random.default_rng(2)
    v = rng.uniform(0, 1, (3000, 3)) * [L.rmax for L in C.local] * 0.6
    alone = []
    for i in range(3):
        w = np.zeros_like(v)
        w[:, i] = v[:, i]
        alone.append(C.chain(w)[0])
    both = C.chain(v)[0]
    assert np.array_equal(both, np.all(alone, 0))
    assert 0.05 < both.mean() < 0.95   # the test separates: some vectors in, some out


def test_a_nonlinear_ring_certificate_is_sound_by_simulation(ring6):
    """Points the 6-D ring's certificate admits stay safe and converge (plain float64
    simulation until they enter the core's inner ellipse)."""
    C = ring6
    s = C.system
    rng = np.random.default_rng(3)
    # points in the product of the blocks' largest safe levels, where certified points lie
    z = rng.normal(size=(20000, s.n))
    x = np.zeros_like(z)
    for L, b, r in zip(C.local, C.net.blocks, np.minimum(C.safe, 0.4)):
        zb = z[:, list(b)]
        zb = zb / np.linalg.norm(zb, axis=1, keepdims=True) * r * rng.uniform(0, 1, (len(z), 1)) ** (1 / len(b))
        x[:, list(b)] = zb @ np.linalg.inv(np.linalg.cholesky(L.P)).T
    m = C.member(x)
    assert m.sum() > 500
    P, c = C.core_quadratic()
    assert in_safe_doa(s, P, c, x[m], steps=4000).all()
    # the obstacle's block is held below its safe radius
    assert C.safe[0] < C.own[0][-1] and np.all(C.radii(x[m])[:, 0] <= C.safe[0])
    # tables lowered by hand admit points that leave S or do not converge: the test can fail
    forged = dataclasses.replace(C, table=tuple(T * 0.8 for T in C.table))
    u = rng.uniform(s.lo, s.hi, (20000, s.n))
    f = forged.member(u)
    assert f.sum() > C.member(u).sum() and not in_safe_doa(s, P, c, u[f], steps=4000).all()


def test_a_network_the_method_cannot_take_is_refused_naming_why():
    with pytest.raises(InvalidSystem, match="no subsystems"):
        compose.interconnection(System(name="plain", states=sp.symbols("a b"), f=[sp.Symbol("a") / 2, sp.Symbol("b") / 2],
                                       domain=[(-1, 1)] * 2))
    x1, y1, x2, y2 = sp.symbols("x1 y1 x2 y2")
    s = ring(2)
    with pytest.raises(InvalidSystem, match="exactly once"):
        compose.interconnection(s, [[x1, y1], [x2]])
    with pytest.raises(InvalidSystem, match="not a state"):
        compose.interconnection(s, [[x1, y1], [x2, sp.Symbol("q")]])
    across = System(name="across", states=[x1, y1, x2, y2], f=s.f, domain=s.domain, subsystems=s.subsystems,
                    g=[1 + sp.Rational(1, 25) - ((x1 - sp.Rational(1, 2))**2 + (x2 - sp.Rational(1, 2))**2) / sp.Rational(1, 25)])
    with pytest.raises(InvalidSystem, match="obstacle g\\[0\\] reads blocks \\[1, 2\\]"):
        compose.interconnection(across)
    strong = ring(3, k=sp.Rational(1, 2))
    with pytest.raises(InvalidSystem, match="small-gain"):
        compose.certify(strong, own_bins=8, nb_bins=2, cells=16, progress=False)
