import sys
from pathlib import Path

import pytest
import sympy as sp

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT.parent / "shared" / "reference"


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
    """The paper authors' networks (../shared/reference); the test is skipped, saying so, without them."""
    if not (REFERENCE / "van_der_pol.npz").is_file():
        pytest.skip(f"the authors' networks are not at {REFERENCE}")
    return REFERENCE


BOOK_ARTIFACTS = ROOT / "book" / "artifacts"  # the models the book's build trained (`make test` builds it first)


@pytest.fixture(scope="session")
def vdp_model(tmp_path_factory):
    """The quick-profile Van der Pol network (seed 0): (MLP, path). The one the book's build
    trained for the same system, settings and seed where there is one (`train.cached_model`,
    whose file name is a hash of the three), else trained once per session."""
    from safedoa.systems import load_system
    from safedoa.train import cached_model, settings_for

    vdp = load_system("van_der_pol")
    folder = BOOK_ARTIFACTS if BOOK_ARTIFACTS.is_dir() else tmp_path_factory.mktemp("vdp-model")
    return cached_model(vdp, settings_for(vdp, "quick"), 0, folder)
