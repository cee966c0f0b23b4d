"""Value functions: the Lyapunov and Zubov equations, the characterisation theorem, value
iteration, and the ground-truth area."""
import numpy as np
import pytest
import sympy as sp
import torch

from safedoa import InvalidSystem, System, ValueFunctions, load_system, safe_doa_grid, value_iteration

ROUNDING = 1e-12  # float64 rounding in sums of O(10) terms


def random_points(system, n, seed=0):
    rng = np.random.default_rng(seed)
    return torch.from_numpy(rng.uniform(system.lo, system.hi, size=(n, system.n)))


@pytest.fixture(scope="module", params=["van_der_pol", "two_machine"])
def values(request):
    return ValueFunctions(load_system(request.param))


def test_gamma_xi_beta(values):
    x = random_points(values.system, 2000)
    g = values.system.g_torch(x)
    gamma = values.gamma(x)
    assert torch.all(torch.isinf(gamma[g >= 1])) and torch.all(gamma[g < 1] >= 1)
    xi, beta = values.xi(x), values.beta(x)
    assert torch.all((xi >= 0) & (xi <= 1))
    safe = g < 1
    # on the safe set, (1 - xi)(1 + beta) = exp(-gamma alpha) exp(gamma alpha) = 1
    # (checked where 1 - xi = exp(-gamma alpha) is not rounded away, gamma alpha < 10)
    ok = safe & (values.gamma_alpha(x) < 10)
    assert torch.allclose((1 - xi[ok]) * (1 + beta[ok]), torch.ones_like(xi[ok]), rtol=1e-9)
    assert torch.all(xi[~safe] == 1) and torch.all(torch.isinf(beta[~safe]))
    assert float(values.xi(torch.zeros(1, 2, dtype=torch.float64))) == 0.0


def test_gamma_is_one_without_obstacles():
    vf = ValueFunctions(load_system("power_4d"))
    x = random_points(vf.system, 100)
    assert torch.all(vf.gamma(x) == 1)


def test_lyapunov_and_zubov_equations(values):
    """V(x) = gamma alpha + V(f(x)); Zubov (1) everywhere; Zubov (2) on S; up to the tails."""
    x = random_points(values.system, 3000, seed=1)
    fx = values.system.f_torch(x)
    sx, sf = values.simulate(x), values.simulate(fx)
    ga = values.gamma_alpha(x)
    tails = sx.tail + sf.tail + ROUNDING
    inside = sx.in_doa
    assert inside.sum() > 300 and (~inside).sum() > 300
    # membership is the same for x and f(x) (invariance of the safe DOA), unless x is unsafe
    assert torch.equal(inside, sf.in_doa & torch.isfinite(ga))
    lyap = sx.V - ga - sf.V
    assert torch.all(lyap[inside].abs() <= tails[inside])
    assert torch.all(torch.isinf(sx.V[~inside]))
    zubov1 = sx.W - sf.W - values.xi(x) * (1 - sf.W)
    assert torch.all(zubov1.abs() <= tails)  # everywhere, outside the DOA too (W = 1 both sides)
    safe = values.system.g_torch(x) < 1
    zubov2 = sx.W - sf.W - values.beta(x) * (1 - sx.W)
    assert torch.all(zubov2[safe].abs() <= ((1 + values.beta(x)) * tails)[safe])


def test_tail_estimate_bounds_the_truncation_error():
    """Stopping at |x_k| <= 1e-3 instead of 1e-8 changes V by less than the stated tail."""
    system = load_system("van_der_pol")
    x = random_points(system, 2000, seed=2)
    coarse = ValueFunctions(system, converge_radius=1e-3).simulate(x)
    fine = ValueFunctions(system, converge_radius=1e-8).simulate(x)
    ok = coarse.in_doa
    assert torch.equal(ok, fine.in_doa)
    err = fine.V[ok] - coarse.V[ok]
    assert torch.all(err >= 0) and torch.all(err <= coarse.tail[ok])
    assert torch.all(fine.tail[ok] < 1e-13)  # the default radius 1e-6 gives tails below 1e-9


def test_membership_matches_plain_simulation():
    """{V < inf} agrees with a point-by-point float64 simulation that shares no batching code."""
    system = load_system("van_der_pol")
    x = random_points(system, 60, seed=3).numpy()
    sim = ValueFunctions(system).simulate(torch.from_numpy(x))
    for p, inside in zip(x, sim.in_doa.tolist()):
        safe, z = True, p.copy()
        for _ in range(5000):
            if system.g_point(z) >= 1:
                safe = False
                break
            z = system.evaluate_point(z)
            if np.linalg.norm(z) < 1e-6 or np.abs(z).max() > 1e3:
                break
        assert inside == (safe and np.linalg.norm(z) < 1e-6)


def test_value_iteration_converges_to_simulated_W():
    vf = ValueFunctions(load_system("van_der_pol"))
    doa = safe_doa_grid(vf, 101)
    from_zero = value_iteration(vf, 101, w0=0.0, tol=1e-10)
    from_one = value_iteration(vf, 101, w0=1.0, tol=1e-10)
    assert from_zero.converged and from_one.converged
    # the fixed point does not depend on the start (uniqueness, Section VIII)
    assert np.max(np.abs(from_zero.W - from_one.W)) < 1e-8
    err = np.abs(from_zero.W - doa.W)
    assert err.mean() < 0.005 and err.max() < 0.06  # interpolation error of a 101 x 101 grid
    # and it separates the DOA: W < 1 - 1e-3 inside away from the boundary, ~1 outside
    assert np.mean((from_zero.W < 0.999) == (doa.W < 0.999)) > 0.98


def test_van_der_pol_area():
    # reference computation: about 10.15 on a 401 x 401 grid
    doa = safe_doa_grid(ValueFunctions(load_system("van_der_pol")), 401)
    assert abs(doa.area - 10.15) < 0.03
    assert doa.counts["undecided after max_steps"] == 0


def test_nan_dynamics_are_reported():
    x = sp.Symbol("x")
    with pytest.raises(InvalidSystem, match=r"f is not finite at x = \[-3.0\] in X"):  # refused at once
        System(name="logmap", states=[x], f=[x / 2 + sp.log(1 + x) / 10], domain=[(-3, 3)])
    # finite on X, NaN outside it: a simulation that leaves X says where
    s = System(name="logmap", states=[x], f=[x / 2 + sp.log(1 + x) / 10], domain=[(-0.9, 3)])
    with pytest.raises(InvalidSystem, match=r"f is not finite at x = \[-2.0\]"):
        ValueFunctions(s).simulate(torch.tensor([[0.5], [-2.0]], dtype=torch.float64))


def test_bad_parameters():
    s = load_system("van_der_pol")
    with pytest.raises(ValueError, match="mu must be positive"):
        ValueFunctions(s, mu=0)
    with pytest.raises(ValueError, match="grid must be an integer >= 2"):
        safe_doa_grid(ValueFunctions(s), 1)
    with pytest.raises(ValueError, match="initial states must be finite"):
        ValueFunctions(s).simulate(torch.tensor([[np.nan, 0.0]], dtype=torch.float64))


def test_the_cached_safe_doa_is_the_simulated_one_and_is_read_back(tmp_path, monkeypatch):
    import safedoa.truth.values as values
    from safedoa.truth.values import cached_safe_doa

    vdp = load_system("van_der_pol")
    fresh = safe_doa_grid(ValueFunctions(vdp), 41)
    first = cached_safe_doa(vdp, 41, tmp_path)
    (path,) = tmp_path.glob("van_der_pol-doa-41-*.npz")
    monkeypatch.setattr(values, "safe_doa_grid", lambda *a, **k: pytest.fail("simulated again"))
    again = cached_safe_doa(vdp, 41, tmp_path)
    for doa in (first, again):
        assert np.array_equal(doa.inside, fresh.inside) and np.array_equal(doa.V, fresh.V)
        assert doa.area == fresh.area and doa.counts == fresh.counts
    whole = path.read_bytes()
    for corrupt in (b"not an npz", whole[: len(whole) // 2]):  # simulated again, not read
        path.write_bytes(corrupt)
        monkeypatch.undo()
        assert np.array_equal(cached_safe_doa(vdp, 41, tmp_path).inside, fresh.inside)
    # the figures' slices of the true safe DOA are kept the same way
    from safedoa.reports.plots import slice_doa
    axes, inside = slice_doa(vdp, (0, 1), 41, tmp_path)
    assert np.array_equal(inside, fresh.inside) and np.allclose(axes[0], fresh.axes[0])
    monkeypatch.setattr(ValueFunctions, "simulate", lambda *a, **k: pytest.fail("simulated again"))
    assert np.array_equal(slice_doa(vdp, (0, 1), 41, tmp_path)[1], inside)
    monkeypatch.undo()
    other = System(name="van_der_pol", states=vdp.states, f=[e * 0.99 for e in vdp.f], domain=vdp.domain, g=vdp.g)
    cached_safe_doa(other, 41, tmp_path)  # same name, other dynamics: a file of its own
    assert len(list(tmp_path.glob("van_der_pol-doa-41-*.npz"))) == 2
