"""The learner on systems it was not tuned for (quick profile): the scale of alpha chosen from
the data, W_N(0) about 0, a good fit of the safe DOA, and a certificate that check accepts."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from safedoa.systems import load_system
from safedoa.train import PAPER_SCALE, Settings, auto_alpha_scale, evaluate, settings_for

HERE = Path(__file__).parent
SPECS = [f"{HERE / 'user_systems.py'}:{name}" for name in ("fast", "slow", "three")]


def run(*args):
    return subprocess.run([sys.executable, "-m", "safedoa", *args], capture_output=True, text=True)


def test_the_scale_is_chosen_for_user_systems_and_kept_for_the_papers():
    fast = load_system(SPECS[0])
    assert settings_for(fast).alpha_scale == "auto" and settings_for(load_system("van_der_pol")).alpha_scale == PAPER_SCALE
    s = settings_for(fast)
    a = auto_alpha_scale(fast, s)
    assert a > 10  # the map converges in tens of steps: the paper's scale leaves W_hat near 0 on the DOA
    # the rule: the median of W_hat = 1 - exp(-a V_1) over safely converging samples is 1/2
    from safedoa.values import CONVERGED, ValueFunctions
    import torch
    z = torch.from_numpy(fast.lo + (fast.hi - fast.lo) * np.random.default_rng(0).random((2000, 2)))
    sim = ValueFunctions(fast, alpha_scale=a, mu=s.mu).simulate(z)
    w = -torch.expm1(-sim.V[sim.outcome == CONVERGED])
    assert 0.4 < float(torch.median(w)) < 0.6
    with pytest.raises(ValueError, match="alpha_scale"):
        Settings(alpha_scale=-1.0)


# The best IoU in the quick profile must reach the target, 0.85, on each
FLOOR = {"fast": 0.85, "slow": 0.85, "three": 0.85}


@pytest.mark.parametrize("spec", SPECS, ids=["map without dt", "slow Euler", "3-D"])
def test_user_system_trains_and_certifies(spec, tmp_path):
    from safedoa.certificate import certify, write_certificate
    from safedoa.grow import Growth
    from safedoa.network import load_model
    from safedoa.verify import Budget

    system = load_system(spec)
    model = tmp_path / "m.npz"
    out = run("train", spec, "--profile", "quick", "--out", str(model))
    assert out.returncode == 0, out.stderr
    assert "chosen from the data" in out.stdout
    mlp = load_model(model, system.n)
    assert mlp.metadata["alpha_scale_auto"] and mlp.metadata["alpha_scale"] > 0
    grid = 101 if system.n == 2 else 25
    ev = evaluate(system, mlp, grid=grid)
    assert ev["alpha"] == pytest.approx(mlp.metadata["alpha"])  # evaluate reads the scale from the model
    assert abs(ev["W0"]) <= 0.01, ev
    assert ev["best_iou"] >= FLOOR[spec.rsplit(":", 1)[1]], ev
    # a box budget, not a time limit: the same answer on a busy machine
    cells = 100_000 if system.n == 2 else 40_000  # 3-D: 34 cells per axis
    cert, leaves = certify(system, mlp, model_file=str(model), grid=grid, grow=Growth(cells=cells),
                           budget=Budget(boxes=300_000))
    cert["system_spec"] = spec
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    assert cert["verified"], cert.get("reason")
    assert cert["areas"]["certified_coverage"] > cert["areas"]["quadratic_coverage"] + 0.2
    assert cert["areas"]["grown_outside_doa"] == 0
    assert run("check", str(path)).returncode == 0
