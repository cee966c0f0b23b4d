"""The shell form and verified backward reachability: known answers, Monte Carlo, tampering."""
import json

import numpy as np
import pytest
import sympy as sp
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa import System
from safedoa.certificates.grow import Core, Growth, grow_region
from safedoa.certificates.quadratic import quadratic_certificate
from safedoa.certificates.region import load_region
from safedoa.check import check_certificate, sha256
from safedoa.problem.systems import load_system
from safedoa.search.verify import VERIFIED

VDP = load_system("van_der_pol")


def simulate(system, x, steps=3000, radius=1e-3, far=1e6):
    """Plain numpy simulation (sympy.lambdify of f and g, nothing of the certificate code):
    (stays safe at every step, converges to the origin). A trajectory is followed until it
    converges (every |x_i| < radius) or diverges (some |x_i| > far, or NaN)."""
    f = sp.lambdify(system.states, list(system.f), "numpy")
    g = [sp.lambdify(system.states, gj, "numpy") for gj in system.g]
    x = np.array(x, dtype=float).T.copy()
    safe, conv = np.ones(x.shape[1], bool), np.zeros(x.shape[1], bool)
    active = np.arange(x.shape[1])
    for _ in range(steps):
        for gj in g:
            safe[active] &= np.asarray(gj(*x)) < 1
        x = np.array([np.broadcast_to(v, x.shape[1]) for v in f(*x)], dtype=float)
        done = np.all(np.abs(x) < radius, 0)
        conv[active[done]] = True
        keep = ~done & np.all(np.abs(x) <= far, 0)
        active, x = active[keep], x[:, keep]
        if not active.size:
            break
    return safe, conv


def cubic(obstacle=True, n=2):
    """x+ = (x + x^3)/2 in each coordinate: safe DOA (-1, 1)^n without the obstacle (each |x_i|
    decreases inside it, 1 is a fixed point); the obstacle removes its shadow."""
    xs = sp.symbols(f"x1:{n + 1}")
    g = [1 + sp.Rational(1, 64) - ((xs[0] - sp.Rational(3, 5)) ** 2 + (xs[1] - sp.Rational(3, 5)) ** 2)] if obstacle else []
    return System(name="cubic", states=xs, f=[(x + x**3) / 2 for x in xs], domain=[(-1.5, 1.5)] * n, g=g)


def quad_core(system):
    q = quadratic_certificate(system)
    return q, Core(q.P, q.c2)


def test_known_answer_the_grown_region_approaches_the_exact_safe_doa():
    system = cubic(obstacle=False)
    q, core = quad_core(system)
    shares = []
    for cells in (2500, 40000):
        region = grow_region(system, core, Growth(cells=cells, steps=8, split=0))
        lo, hi = region.cells.boxes()
        # every cell lies in the exact safe DOA, the open square (-1, 1)^2 ...
        assert np.all(lo > -1) and np.all(hi < 1)
        # ... and every grid cell that does, joins: the largest union of cells inside it
        from safedoa.certificates.grow import grid_edges
        e = grid_edges(-1.5, 1.5, region.cells.shape[0])
        inside = int(np.sum((e[:-1] > -1) & (e[1:] < 1)))
        assert len(region.cells.index) == inside**2
        assert region.fixed_point
        shares.append(region.cells.volume("all") / 4.0)
    assert shares[0] < shares[1] and shares[1] > 0.9, shares


def test_known_answer_split_cells_fill_the_boundary_layer_and_are_rechecked():
    """Split twice, the border cells' children fill the exact safe DOA (-1, 1)^2 down to the
    grid split twice: every cell of it inside the square is in the region, as a cell of one
    of the three grids. `check_cells` re-proves them, and refuses a child moved to its
    parent's grid or recorded beside its parent."""
    from safedoa.certificates.grow import grid_edges
    from safedoa.check import CELL_ARRAYS, Checker, GrowthClaim, check_cells

    system = cubic(obstacle=False)
    q, core = quad_core(system)
    region = grow_region(system, core, Growth(shape=(49, 49), steps=8, split=2))  # -1 at 8.17 cells: each split adds cells
    cells = region.cells
    e = grid_edges(-1.5, 1.5, cells.shape[0] * 4)
    inside = (e[:-1] > -1) & (e[1:] < 1)
    assert np.array_equal(cells.mask(), np.outer(inside, inside))
    assert region.summary()["cells_per_split"][1] > 0 and region.summary()["cells_per_split"][2] > 0
    assert cells.volume("all") == pytest.approx(inside.sum() ** 2 * (3 / len(inside)) ** 2, rel=1e-12)
    growth = GrowthClaim.of(region.summary(), 2)
    checker = Checker(system.states, system.f, system.g, q.P, [], [])
    index, rounds, steps, splits = region.arrays()
    arrays = dict(zip(CELL_ARRAYS, region.arrays()))
    assert check_cells(checker, growth, arrays, q.P, q.c2)["ok"]
    child = int(np.nonzero(splits == 2)[0][0])
    coarser = splits.copy()
    coarser[child] = 1  # the same index on the grid split once: another cell, four times as large
    assert not check_cells(checker, growth, arrays | {"cells_splits": coarser}, q.P, q.c2)["ok"]
    row, col = np.unravel_index(index[child], cells.shape_at(2))
    parent = np.ravel_multi_index((row // 2, col // 2), cells.shape_at(1))  # its parent, on the grid split once
    twice = [np.append(a, v) for a, v in zip((index, rounds, steps, splits), (parent, rounds[child], steps[child], 1))]
    bad = check_cells(checker, growth, dict(zip(CELL_ARRAYS, twice)), q.P, q.c2)
    assert not bad["ok"] and "overlap" in bad["reason"]


@pytest.mark.parametrize("order", [1, 2])
def test_known_answer_split_cells_fill_the_boundary_layer_in_4d(order):
    """The same in 4-D, split once: on (x + x^3) / 2 per coordinate, exact safe DOA (-1, 1)^4,
    the grid of 7^4 cells holds 3^4 inside it and its border cells' children (14^4) fill the
    rest down to their own grid: 8^4 cells of 14^4, re-proved by `check_cells` with the
    affine form of the recorded order, which refuses a cell whose recorded step count is
    lowered."""
    from safedoa.certificates.grow import grid_edges
    from safedoa.check import CELL_ARRAYS, Checker, GrowthClaim, NotACertificate, check_cells

    system = cubic(obstacle=False, n=4)
    q, core = quad_core(system)
    region = grow_region(system, core, Growth(shape=(7,) * 4, steps=8, split=1, order=order))
    assert region.summary()["order"] == order
    e = grid_edges(-1.5, 1.5, 14)
    inside = (e[:-1] > -1) & (e[1:] < 1)
    assert inside.sum() == 8 and region.summary()["cells_per_split"][1] > 0
    assert np.array_equal(region.cells.mask(), np.einsum("i,j,k,l->ijkl", inside, inside, inside, inside))
    growth = GrowthClaim.of(region.summary(), 4)
    checker = Checker(system.states, system.f, system.g, q.P, [], [])
    arrays = dict(zip(CELL_ARRAYS, region.arrays()))
    assert check_cells(checker, growth, arrays, q.P, q.c2)["ok"]
    rounds, fewer = arrays["cells_round"], arrays["cells_steps"].copy()
    late = int(np.argmax(np.where(rounds > 0, fewer, 0)))
    assert fewer[late] > 1
    fewer[late] = 1
    bad = check_cells(checker, growth, arrays | {"cells_steps": fewer}, q.P, q.c2)
    assert not bad["ok"] and "not re-proved" in bad["reason"]
    with pytest.raises(NotACertificate, match="growth.order"):  # an order check has no form for
        GrowthClaim.of(region.summary() | {"order": 3}, 4)


def test_known_answer_with_an_obstacle_is_safe_by_simulation():
    system = cubic(obstacle=True)
    q, core = quad_core(system)
    region = grow_region(system, core, Growth(cells=40000, steps=8))
    rng = np.random.default_rng(0)
    lo, hi = region.cells.boxes()
    x = lo + (hi - lo) * rng.random(lo.shape)
    safe, conv = simulate(system, x)
    assert safe.all() and conv.all()
    # and the region is large: most of the exact safe DOA (simulated on a grid) is covered
    a = np.linspace(-1.5, 1.5, 301)
    grid = np.stack(np.meshgrid(a, a, indexing="ij"), -1).reshape(-1, 2)
    s, c = simulate(system, grid)
    truth = s & c
    inside = region.cells.contains(grid) | (np.einsum("bi,ij,bj->b", grid, q.P, grid) <= q.c2)
    assert not np.any(inside & ~truth)
    assert (inside & truth).sum() / truth.sum() > 0.85


@pytest.fixture(scope="module")
def grown(vdp_certificates):
    """Chapter 6's shell-form certificate of the quick Van der Pol network, with its growth."""
    cert, path = vdp_certificates["shell"]
    return path, cert, None


def test_shell_form_contains_the_paper_form(vdp_certificates):
    """(a) and (c) imply (s), and (s) asks less at a larger c2: the shell level at the
    quadratic c2 is at least the paper form's w2 (at the c2 it may have lowered), and (s) is
    verified at it."""
    (paper, _), (shell, _) = vdp_certificates["paper"], vdp_certificates["shell"]
    assert paper["verified"] and shell["verified"] and shell["c2"] == paper["c2_quadratic"] >= paper["c2"]
    assert shell["w2"] >= paper["w2"] - 1e-3
    assert list(shell["conditions"]) == ["s"] and shell["conditions"]["s"]["status"] == VERIFIED


def test_grown_certificate_is_checked_and_grows_the_region(grown):
    path, cert, _ = grown
    assert cert["form"] == "shell" and cert["verified"] and cert["w1"] is None
    a = cert["areas"]
    assert a["grown_coverage"] > a["union_coverage"] + 0.2 and a["grown_coverage"] > 0.9, a
    assert a["grown_outside_doa"] == 0
    assert cert["growth"]["fixed_point"] and cert["growth"]["grown_cells"] > 0
    report = check_certificate(path)
    assert report["valid"], report
    assert report["conditions"]["s"]["ok"] and report["cells"]["ok"]


def test_monte_carlo_every_kind_of_cell_is_safe_and_converges(grown):
    """Points sampled in the core cells and in grown cells of every round and step count,
    simulated by plain numpy: all stay safe and converge."""
    path, cert, _ = grown
    cells = load_region(path).cells
    rng = np.random.default_rng(1)
    kinds = sorted(set(zip(cells.round.tolist(), cells.steps.tolist())))
    assert len(kinds) > 5
    pts = []
    for r, j in kinds:
        which = np.nonzero((cells.round == r) & (cells.steps == j))[0]
        lo, hi = cells.boxes(rng.choice(which, size=min(20, len(which)), replace=False))
        pts.append(lo + (hi - lo) * rng.random(lo.shape))
    safe, conv = simulate(VDP, np.concatenate(pts))
    assert safe.all() and conv.all()


def test_member_cli_agrees_with_simulation(grown, tmp_path):
    path, _, _ = grown
    rng = np.random.default_rng(2)
    x = VDP.lo + (VDP.hi - VDP.lo) * rng.random((400, 2))
    np.save(tmp_path / "p.npy", x)
    out = run("member", path, tmp_path / "p.npy", "--json")
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    inside = np.array(res["inside"])
    assert inside.sum() > 50 and set(res["part"]) >= {"grown cell", "neural"}
    safe, conv = simulate(VDP, x[inside])
    assert safe.all() and conv.all()
    np.save(tmp_path / "bad.npy", np.zeros((3, 3)))
    bad = run("member", path, tmp_path / "bad.npy")
    assert bad.returncode == 2 and "shape (k, 2)" in bad.stderr


def _tampered(path, tmp_path, name, cert_change=None, cells_change=None):
    cert = json.loads(path.read_text())
    data = dict(np.load(path.with_name(cert["leaves_file"])))
    if cells_change:
        cells_change(data)
    np.savez(tmp_path / f"{name}.leaves.npz", **data)
    (tmp_path / cert["model_file"]).write_bytes((path.parent / cert["model_file"]).read_bytes())  # beside it
    cert = dict(cert, leaves_file=f"{name}.leaves.npz", leaves_sha256=sha256(tmp_path / f"{name}.leaves.npz"))
    if cert_change:
        cert = cert_change(cert)
    (tmp_path / f"{name}.json").write_text(json.dumps(cert))
    return check_certificate(tmp_path / f"{name}.json")


def test_check_rejects_tampered_cells_and_levels(grown, tmp_path):
    path, _, _ = grown
    cert = json.loads(path.read_text())
    data = np.load(path.with_name(cert["leaves_file"]))
    rounds = data["cells_round"]
    shape = tuple(cert["growth"]["shape"])
    late = int(np.argmax(rounds))  # a cell of the last round
    assert rounds[late] >= 3

    def moved(d):  # a grown cell moved to the corner of X, outside the safe DOA
        free = np.setdiff1d(np.arange(20), d["cells_index"])[0]
        d["cells_index"] = d["cells_index"].copy()
        d["cells_index"][late] = free

    def early(d):  # a late cell claims the first round
        d["cells_round"] = d["cells_round"].copy()
        d["cells_round"][late] = 1

    reports = {name: _tampered(path, tmp_path, name, **kw) for name, kw in (
        ("moved", {"cells_change": moved}), ("early", {"cells_change": early}),
        ("enlarged", {"cert_change": lambda c: {**c, "growth": {**c["growth"], "shape": [k // 2 for k in shape]}}}),
        ("level", {"cert_change": lambda c: {**c, "w2": c["w2"] + 0.1}}))}
    assert not any(r["valid"] for r in reports.values()), {k: r["valid"] for k, r in reports.items()}
    assert "not re-proved" in reports["early"]["cells"]["reason"]
    assert not reports["level"]["conditions"]["s"]["ok"]


def test_the_default_steps_cover_the_same_time_whatever_the_time_step():
    from pathlib import Path

    from safedoa.certificates.grow import default_steps

    users = Path(__file__).parent / "user_systems.py"
    slow, fast = load_system(f"{users}:slow"), load_system(f"{users}:fast")
    assert [default_steps(s) for s in (VDP, load_system("two_machine"), load_system("power_4d"), slow, fast)] \
        == [12, 12, 229, 60, 8]  # dt 0.1, 0.1, 0.05 (4-D: 2 / (1 - rho(A))), 0.02, none
    assert Growth(cells=100).resolved(slow).steps == 60 and Growth(cells=100, steps=3).resolved(slow).steps == 3
    with pytest.raises(ValueError, match="steps"):
        Growth(steps=0)
