"""The controlled case (safedoa/certificates/control.py, the book's chapter 18): systems with
inputs refused in one line where they break an assumption; the known answer of
x+ = 2 x + u, |u| <= 1, N = (-1, 1); the certificate's own feedback drives every certified
point home safely with controls in U; `check` refuses a cell whose control was changed by
hand and a candidate control outside U; the controller gives NaN outside R."""
import dataclasses
import hashlib
import json
import shutil

import numpy as np
import pytest
import sympy as sp
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa import Controller, Growth, InvalidSystem, Statement, System, certify, write_certificate
from safedoa.certificates.control import closed_loop
from safedoa.certificates.region import load_region
from safedoa.check import check_certificate
from safedoa.problem.systems import double_integrator, pendulum_actuator, pendulum_torque
from safedoa.truth.control import in_polygon, null_controllable_polygon, reference_region
from safedoa.truth.values import grid_points

x, y, u, v = sp.symbols("x y u v")


def linear(a=2.0):
    return System("linear_1d", [x], [a * x + u], [(-3, 3)], inputs={u: (-1, 1)}, dt=0.1)


@pytest.mark.parametrize("change, message", [
    ({"inputs": {u: (0, 1)}}, "0 is not inside U"),
    ({"f": [2 * x + u + sp.Rational(1, 10)]}, "not an equilibrium at u = 0"),
    ({"f": [2 * x + 0 * u]}, "not stabilisable"),
    ({"disturbances": {v: (0, 1)}, "f": [2 * x + u * v]}, "inputs and disturbances together are not supported"),
    ({"g": [u * x]}, "uses the input"),
    ({"f": [2 * x + sp.sqrt(u - 2)]}, "not finite"),
])
def test_a_system_with_inputs_is_refused_in_one_line_naming_the_problem(change, message):
    spec = {"name": "bad", "states": [x], "f": [2 * x + u], "domain": [(-3, 3)], "inputs": {u: (-1, 1)}} | change
    with pytest.raises(InvalidSystem, match=message) as exc:
        System(**spec)
    assert "\n" not in str(exc.value)
    with pytest.raises(InvalidSystem, match="it has inputs"):
        linear().evaluate_point([0.0])  # a map x+ = f(x) needs a feedback or an input value
    with pytest.raises(InvalidSystem, match="a feedback K must be a finite 1 x 1 matrix"):
        linear().closed_loop([[1.0, 2.0]])


@pytest.fixture(scope="module")
def known(tmp_path_factory):
    out = tmp_path_factory.mktemp("linear") / "c.json"
    return write_certificate(*certify(linear(), None, grow=Growth(cells=600)), out)


def test_the_known_answer_in_1d_is_certified_inside_n_and_to_95_percent_of_it(known):
    report = check_certificate(known)
    assert report["valid"], report
    keys = [o["key"] for o in report["obligations"]]
    assert {"feedback", "controls", "controlled cells re-proved"} <= set(keys)
    region = load_region(known)
    lo, hi = region.cells.boxes(region.cells.round > 0)
    r = np.sqrt(region.c2 / region.P[0, 0])  # E = [-r, r]
    left, right = min(lo.min(), -r), max(hi.max(), r)
    assert -1 < left and right < 1, (left, right)  # inside N = (-1, 1): the certificate is sound
    xs = np.linspace(-1, 1, 20001)[1:-1, None]
    assert region.contains(xs)[0].mean() >= 0.95
    ref = reference_region(linear(), 601)  # the reference estimate, on a grid of spacing 0.01
    pts = ref.axes[0][ref.inside]
    assert -1 < pts.min() <= -0.98 and 0.98 <= pts.max() < 1


def test_the_certificates_own_feedback_drives_certified_points_home_and_is_nan_outside(known, tmp_path):
    kappa, region = Controller.load(known), load_region(known)
    xs = np.linspace(-1.2, 1.2, 2401)[:, None]
    inside = region.contains(xs)[0]
    assert np.array_equal(~np.isnan(kappa(xs)[:, 0]), inside)  # defined exactly on R
    sim = closed_loop(linear(), kappa, xs[inside], 300)
    assert sim["failures"] == 0 and sim["final"] < 1e-3, sim
    np.save(tmp_path / "x.npy", np.array([[0.5], [1.5]]))
    r = run("control", known, tmp_path / "x.npy", "--json")
    assert r.returncode == 0, r.stderr
    said = json.loads(r.stdout)["u"]
    assert said[1] is None and said[0] == pytest.approx(kappa(np.array([[0.5]]))[0].tolist())


def test_check_refuses_a_control_changed_by_hand_and_one_outside_u(known, tmp_path):
    data = json.loads(known.read_text())
    for f in (known, known.with_name(data["leaves_file"])):
        shutil.copy(f, tmp_path / f.name)
    leaves = dict(np.load(known.with_name(data["leaves_file"])))
    grown = np.nonzero(leaves["cells_round"] > 1)[0][0]
    controls = np.array(data["growth"]["controls"])
    # a cell of a later round given the control that pushes it away from the origin
    x0 = -3 + 6 * (leaves["cells_index"][grown] + 0.5) / data["growth"]["shape"][0]
    away = int(np.argmax(controls[:, 0] * np.sign(x0)))
    assert leaves["cells_control"][grown] != away
    leaves["cells_control"][grown] = away
    np.savez_compressed(tmp_path / data["leaves_file"], **leaves)
    data["leaves_sha256"] = hashlib.sha256((tmp_path / data["leaves_file"]).read_bytes()).hexdigest()
    (tmp_path / "c.json").write_text(json.dumps(data))
    report = check_certificate(tmp_path / "c.json")
    assert not report["valid"] and report["failed"] == "controlled cells re-proved", report
    for K in ([[-0.5]], [[float("nan")]]):  # a feedback other than the one (q) was proved for
        mutant = json.loads(json.dumps(data)) | {"control": {"K": K}}
        (tmp_path / "k.json").write_text(json.dumps(mutant))
        report = check_certificate(tmp_path / "k.json")
        assert not report["valid"] and report["failed"] in ("feedback", "(q)", "closed form", "E in X"), (K, report)
    data["growth"]["controls"][away] = [2.0 * np.sign(x0)]  # outside U = [-1, 1]
    (tmp_path / "c.json").write_text(json.dumps(data))
    report = check_certificate(tmp_path / "c.json")
    assert not report["valid"] and report["failed"] == "controls", report


@pytest.mark.parametrize("steps", [None, 12])  # memoryless (the 2-D default), and controls held up to 12 steps
def test_a_2d_certificate_with_an_obstacle_is_sound_in_closed_loop(tmp_path, steps):
    system = double_integrator()
    cert, leaves = certify(system, None, grow=Growth(cells=4000, split=0, steps=steps), grid=101)
    assert cert["growth"]["steps"] == (steps or 1)
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    assert check_certificate(path)["valid"]
    assert cert["areas"]["certified_coverage"] > 0.5, cert["areas"]
    region, kappa = load_region(path), Controller.load(path)
    rng = np.random.default_rng(0)
    pts = rng.uniform(system.lo, system.hi, (4000, 2))
    pts = pts[region.contains(pts)[0]]
    assert len(pts) > 500
    sim = closed_loop(system, kappa, pts, 1000)
    assert sim["failures"] == 0, sim
    statement = Statement.of_json(cert["statement"])
    assert statement.inputs == ((u, -1.0, 1.0),)
    weaker = Statement.of(dataclasses.replace(system, inputs={u: (-0.5, 0.5)}))
    assert statement.mismatch(weaker).startswith("the inputs differ")


@pytest.fixture(scope="module")
def actuator(tmp_path_factory):
    """pendulum_actuator (3-D) on a small budget: cells that hold their control for j steps."""
    system = pendulum_actuator()
    out = tmp_path_factory.mktemp("actuator") / "c.json"
    return system, write_certificate(*certify(system, None, grow=Growth(cells=100_000, split=0), grid=41), out)


@pytest.mark.xdist_group("actuator")  # one certificate, made once
def test_a_3d_certificate_holds_its_controls_and_is_sound_in_closed_loop(actuator):
    system, path = actuator
    report = check_certificate(path)
    assert report["valid"], report
    assert "held for the cell's j <= 12 steps" in report["claim"], report["claim"]
    cert = json.loads(path.read_text())
    assert cert["growth"]["steps"] == 12 and cert["areas"]["certified_coverage"] > 0.6, cert["areas"]  # measured 0.73
    kappa, region = Controller.load(path), load_region(path)
    rng = np.random.default_rng(1)
    pts = rng.uniform(system.lo, system.hi, (20_000, 3))
    pts = pts[region.contains(pts)[0]][:2000]
    u, hold = kappa.plan(pts)
    assert hold.max() > 1 and np.all(hold >= 1) and not np.isnan(u).any()
    sim = closed_loop(system, kappa, pts, 1500)
    assert sim["failures"] == 0, sim
    out = kappa.plan(np.array([[1.5, 2.5, 1.0]]))  # a corner of X, outside R
    assert np.isnan(out[0]).all() and out[1][0] == 0
    np.save(path.with_name("x.npy"), np.vstack([pts[:3], [[1.5, 2.5, 1.0]]]))
    r = run("control", path, path.with_name("x.npy"), "--json")
    assert r.returncode == 0, r.stderr
    said = json.loads(r.stdout)
    assert said["hold"] == hold[:3].tolist() + [0] and said["u"][3] is None
    r = run("plot", path, "--grid", 41, "--out", path.with_name("c.png"))  # two slices through the origin
    assert r.returncode == 0 and path.with_name("c.png").stat().st_size > 10_000, r.stderr


@pytest.mark.xdist_group("actuator")  # one certificate, made once
def test_check_refuses_a_hold_changed_by_hand(actuator, tmp_path):
    _, path = actuator
    data = json.loads(path.read_text())
    for f in (path, path.with_name(data["leaves_file"])):
        shutil.copy(f, tmp_path / f.name)
    leaves = dict(np.load(path.with_name(data["leaves_file"])))
    long = np.nonzero(leaves["cells_steps"] >= 6)[0]
    leaves["cells_steps"][long] = 1  # a cell that needs j >= 6 steps told to arrive after one
    np.savez_compressed(tmp_path / data["leaves_file"], **leaves)
    data["leaves_sha256"] = hashlib.sha256((tmp_path / data["leaves_file"]).read_bytes()).hexdigest()
    (tmp_path / "c.json").write_text(json.dumps(data))
    report = check_certificate(tmp_path / "c.json")
    assert not report["valid"] and report["failed"] == "controlled cells re-proved", report


def free_double_integrator():
    """The double integrator without obstacle: linear, S = X, so N is a polygon."""
    x1, x2 = sp.symbols("x1 x2")
    h = sp.Float(0.1)
    return System("double_integrator_free", [x1, x2], [x1 + h * x2, x2 + h * u], [(-2, 2), (-2, 2)], dt=0.1,
                  inputs={u: (-1, 1)})


def test_the_2d_linear_known_answer_by_polytope_iteration(tmp_path):
    system = free_double_integrator()
    V, k = null_controllable_polygon(system)
    assert 10 < k < 20_000 and len(V) > 8
    with pytest.raises(ValueError, match="no obstacle"):
        null_controllable_polygon(double_integrator())
    with pytest.raises(ValueError, match="linear in x and u"):
        null_controllable_polygon(pendulum_torque())
    ref = reference_region(system, 201)  # the grid estimate against the exact region
    pts = grid_points(ref.axes)
    exact, est = in_polygon(V, pts), ref.inside.reshape(-1)
    assert (exact & est).sum() >= 0.99 * exact.sum() and (est & ~exact).sum() <= 0.01 * exact.sum()
    cert, leaves = certify(system, None, grow=Growth(cells=40_000, split=1), grid=201)
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    assert check_certificate(path)["valid"]
    region = load_region(path)
    lo, hi = region.cells.boxes(region.cells.round > 0)
    corners = np.concatenate([np.stack([a[:, 0], b[:, 1]], 1) for a in (lo, hi) for b in (lo, hi)])
    assert in_polygon(V, corners, tol=1e-9).all()  # every certified cell inside the exact N (it is convex)
    certified = region.contains(pts)[0]
    assert not (certified & ~in_polygon(V, pts, tol=1e-9)).any()  # the core too
    assert certified[exact].mean() >= 0.9  # measured: see the book's chapter 11
