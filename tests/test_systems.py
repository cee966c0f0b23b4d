"""Systems: the paper's definitions, the derived torch map, and every validation error."""
import numpy as np
import pytest
import sympy as sp
import torch

from safedoa import InvalidSystem, System, load_system, lyapunov_matrix
from safedoa.problem.systems import REGISTRY

x1, x2 = sp.symbols("x1 x2")


def make(**kw):
    base = dict(name="t", states=[x1, x2], f=[0.5 * x1, 0.5 * x2], domain=[(-1, 1), (-1, 1)])
    return System(**(base | kw))


@pytest.mark.parametrize("name", list(REGISTRY))
def test_torch_map_matches_plain_evaluation(name):
    s = load_system(name)
    if s.inputs:  # the map at an input value off 0
        s = s.at_input(s.U[1] / 3)
    rng = np.random.default_rng(0)
    x = rng.uniform(s.lo, s.hi, size=(50, s.n))
    ft = s.f_torch(torch.from_numpy(x)).numpy()
    fp = np.array([s.evaluate_point(p) for p in x])
    np.testing.assert_allclose(ft, fp, rtol=1e-13, atol=1e-13)
    gt = s.g_torch(torch.from_numpy(x)).numpy()
    gp = np.array([s.g_point(p) for p in x])
    np.testing.assert_allclose(gt, gp, rtol=1e-13, atol=1e-13)
    f32 = s.f_torch(torch.from_numpy(x).float())
    assert f32.dtype == torch.float32 and np.allclose(f32.numpy(), fp, atol=1e-5)


def test_paper_quadratic_lyapunov_functions():
    # Section XI: V_P = 16.3896 x1^2 + 11.4027 x2^2 - 11.1403 x1 x2 (Van der Pol) and
    # V_P = 21.9377 x1^2 + 33.6321 x2^2 + 21.6816 x1 x2 (two-machine), with Q = I.
    P = lyapunov_matrix(load_system("van_der_pol").A)
    assert np.allclose([P[0, 0], P[1, 1], 2 * P[0, 1]], [16.3896, 11.4027, -11.1403], atol=1e-4)
    P = lyapunov_matrix(load_system("two_machine").A)
    assert np.allclose([P[0, 0], P[1, 1], 2 * P[0, 1]], [21.9377, 33.6321, 21.6816], atol=1e-4)
    A = load_system("power_4d").A
    P = lyapunov_matrix(A)
    assert np.allclose(A.T @ P @ A - P, -np.eye(4), atol=1e-10)


def test_paper_systems_definitions():
    vdp = load_system("van_der_pol")
    assert vdp.domain == ((-2.5, 2.5), (-3.5, 3.5)) and vdp.dt == 0.1
    assert vdp.g_point([1.0, 1.0]) > 1 and vdp.g_point([1.26, 1.0]) < 1 < vdp.g_point([1.24, 1.0])
    tm = load_system("two_machine")
    assert tm.domain == ((-1.0, 1.0), (-0.5, 0.5))
    for c in ([0.25, 0.25], [0.25, -0.25]):
        assert tm.g_point(c) > 1 and tm.g_point([c[0] + 0.126, c[1]]) < 1
    p4 = load_system("power_4d")
    assert p4.n == 4 and p4.dt == 0.05 and not p4.g
    assert p4.domain == ((-3.5, 3.5),) * 4


def test_hessians_are_symbolic_second_derivatives():
    vdp = load_system("van_der_pol")
    H = vdp.hessians[1]  # f2 = x2 + dt (x1 + (x1^2 - 1) x2)
    assert sp.simplify(H[0, 0] - 0.2 * x2) == 0 and sp.simplify(H[0, 1] - 0.2 * x1) == 0


@pytest.mark.parametrize("kw, message", [
    (dict(f=[0.5 * x1 + 0.1, 0.5 * x2]), "origin is not an equilibrium"),
    (dict(f=[1.1 * x1, 0.5 * x2]), "not Schur: spectral radius 1.1"),
    (dict(g=[1 + 0 * x1]), "origin is not strictly safe: g(0) = 1"),
    (dict(g=[2 - x1]), "origin is not strictly safe"),
    (dict(domain=[(0.1, 1), (-1, 1)]), "origin is not inside the box"),
    (dict(domain=[(-1, 1), (-1, 0)]), "origin is not inside the box"),
    (dict(domain=[(1, -1), (-1, 1)]), "domain is empty along x1: lo = 1.0 >= hi = -1.0"),
    (dict(domain=[(-1, 1)]), "domain must be 2 pairs"),
    (dict(domain=[(-1, float("nan")), (-1, 1)]), "domain[0] hi must be finite"),
    (dict(f=[0.5 * x1]), "f has 1 components but there are 2 states"),
    (dict(f=[0.5 * x1 + sp.Symbol("k") * x2, 0.5 * x2]), "uses symbols ['k'] that are not states"),
    (dict(f=[0.5 * sp.floor(x1), 0.5 * x2]), "operation floor"),
    (dict(f=[0.5 * x1 + sp.log(x1 + 1) - sp.log(x1 + 1), sp.log(x2)]), "f(0) is not finite"),
])
def test_validation_errors(kw, message):
    with pytest.raises(InvalidSystem) as err:
        make(**kw)
    assert message in str(err.value)


def test_wrong_batch_shape_is_refused():
    s = make()
    with pytest.raises(InvalidSystem, match=r"expected a tensor of shape \(batch, 2\), got \(5, 3\)"):
        s.f_torch(torch.zeros(5, 3))


def test_user_system_file(user_system_file):
    s = load_system(f"{user_system_file}:mine")
    assert s.name == "mine" and s.n == 2 and len(s.g) == 1


def test_user_system_errors(user_system_file, tmp_path):
    with pytest.raises(InvalidSystem, match="does not exist"):
        load_system(f"{tmp_path}/nope.py:mine")
    with pytest.raises(InvalidSystem, match="defines no 'other'"):
        load_system(f"{user_system_file}:other")
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(InvalidSystem, match="failed to load: RuntimeError: boom"):
        load_system(f"{broken}:x")
    with pytest.raises(InvalidSystem, match="unknown system 'vanderpol'"):
        load_system("vanderpol")
