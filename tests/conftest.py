import os
from pathlib import Path

import pytest

import safedoa  # noqa: F401  # first: pins the CPU kernels (safedoa.base.kernels) before numpy loads

ROOT = Path(__file__).resolve().parents[1]

# torch on one thread, here and in nbval's kernels (which inherit it), as the book's build runs
# its kernels (tools/run_notebooks.py): what a chapter prints does not depend on the number of
# cores, and the tests run on one worker per core (pytest -n auto, pyproject.toml)
os.environ["OMP_NUM_THREADS"] = "1"

REFERENCE = ROOT / "reference"  # the paper authors' networks, carried in the repository (reference/README.md)


@pytest.fixture
def user_system_file(tmp_path):
    """A user system file defining a damped linear-plus-cubic map with one obstacle."""
    path = tmp_path / "my_system.py"
    path.write_text(
        "import sympy as sp\n"
        "from safedoa import System\n"
        "x, y = sp.symbols('x y')\n"
        "mine = System(name='mine', states=[x, y], f=[0.9 * x + 0.1 * y, -0.1 * x + 0.8 * y + 0.05 * x**3],\n"
        "              domain=[(-2, 2), (-2, 2)], g=[1 + 0.04 - ((x - 1)**2 + y**2)], dt=0.1)\n"
    )
    return path


@pytest.fixture
def reference():
    """The paper authors' networks (reference/, part of the repository: a checkout without
    them is broken, and the test fails saying so)."""
    missing = [n for n in ("van_der_pol", "two_machine", "power_4d") if not (REFERENCE / f"{n}.npz").is_file()]
    assert not missing, f"the authors' networks {missing} are missing from {REFERENCE}"
    return REFERENCE


BOOK_ARTIFACTS = ROOT / "book" / "artifacts"  # what the book's build made (`make test` builds it first)


@pytest.fixture(scope="session")
def artifacts(tmp_path_factory):
    """Where the tests keep the models and certificates the book makes too: the book's
    artifacts folder where it is there, so that the tests read what the build computed (keyed
    by how it was made and by the code, `learner.cached_model`, `pipeline.certified`), else
    a folder of this session."""
    return BOOK_ARTIFACTS if BOOK_ARTIFACTS.is_dir() else tmp_path_factory.mktemp("artifacts")


@pytest.fixture(scope="session")
def vdp_model(artifacts):
    """The quick-profile Van der Pol network (seed 0) of chapters 4 and 6: (MLP, path)."""
    from safedoa.learning.learner import cached_model, settings_for
    from safedoa.problem.systems import load_system

    vdp = load_system("van_der_pol")
    return cached_model(vdp, settings_for(vdp, "quick"), 0, artifacts)


@pytest.fixture(scope="session")
def vdp_mu_model(artifacts):
    """Chapter 10's network of van_der_pol_mu(0.2) (mu in [0.8, 1.2]), trained on the robust
    Zubov equation with chapter 6's settings (quick profile, seed 0): (MLP, path)."""
    from safedoa.learning.learner import cached_model, settings_for
    from safedoa.problem.systems import load_system, van_der_pol_mu

    return cached_model(van_der_pol_mu(0.2), settings_for(load_system("van_der_pol"), "quick"), 0, artifacts)


@pytest.fixture(scope="session")
def vdp_certificates(artifacts, vdp_model):
    """Chapter 6's certificates of that network, made as it makes them (grid 201): {"paper":
    (cert, path), "shell": (cert, path)}, the shell form with 200000 cells of growth."""
    from safedoa.certificates.grow import Growth
    from safedoa.certificates.pipeline import certified
    from safedoa.problem.systems import load_system
    from safedoa.truth.values import cached_safe_doa

    vdp, (mlp, model) = load_system("van_der_pol"), vdp_model
    doa = cached_safe_doa(vdp, 201, artifacts)
    paper = certified(artifacts / "van_der_pol-quick-paper.json", vdp, mlp, model, grid=201, form="paper", doa=doa)
    shell = certified(artifacts / "van_der_pol-quick.json", vdp, mlp, model, grid=201, quadratic=paper[0],
                      grow=Growth(cells=200_000), doa=doa)
    return {"paper": paper, "shell": shell}


# The slowest tests (tens of seconds each; `pytest --durations=30` after `make book`), run first
# in this order, so that the two workers end together rather than one waiting on the other
LONGEST_FIRST = ["test_user_systems.py::test_user_system_trains_and_certifies[3-D]", "test_distributed.py",
                 "test_user_systems.py::test_user_system_trains_and_certifies[slow Euler]",
                 "test_sweep.py::test_a_two_worker_sweep",
                 "test_control.py::test_a_3d", "test_control.py::test_check_refuses_a_hold", "test_user_systems.py::test_user_system_trains_and_certifies",
                 "test_learner.py::test_refinement_rounds", "test_certificate.py::test_cli_"]


def pytest_collection_modifyitems(config, items):
    """With pytest-xdist's loadgroup (pyproject.toml), tests are spread over the workers one
    by one, in the order of `items`, except where they must share a process: each notebook's
    cells (nbval runs them in one kernel, in order) and the tests of one Dask cluster
    (tests/test_distributed.py). The `LONGEST_FIRST` go first (the sort is stable: the
    others, and a notebook's cells, keep their order)."""
    for item in items:
        if item.path.suffix == ".ipynb":
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
        elif item.path.name == "test_distributed.py":
            item.add_marker(pytest.mark.xdist_group("dask-cluster"))

    def rank(item):
        name = f"{item.path.name}::{item.name}"
        return next((k for k, p in enumerate(LONGEST_FIRST) if name.startswith(p)), len(LONGEST_FIRST))
    items.sort(key=rank)
