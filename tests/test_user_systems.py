"""The learner on systems it was not tuned for (quick profile): the scale of alpha chosen from
the data, W_N(0) about 0, a good fit of the safe DOA, and a certificate that check accepts."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from command import run  # safedoa ARGS in this process (tests/command.py)

from safedoa.learning.learner import PAPER_SCALE, Settings, auto_alpha_scale, evaluate, settings_for
from safedoa.problem.systems import load_system
from safedoa.truth.values import ValueFunctions, safe_doa_grid

HERE = Path(__file__).parent
SPECS = [f"{HERE / 'user_systems.py'}:{name}" for name in ("fast", "slow", "three")]


def test_the_scale_is_chosen_for_user_systems_and_kept_for_the_papers():
    fast = load_system(SPECS[0])
    assert settings_for(fast).alpha_scale == "auto" and settings_for(load_system("van_der_pol")).alpha_scale == PAPER_SCALE
    s = settings_for(fast)
    a = auto_alpha_scale(fast, s)
    assert a > 10  # the map converges in tens of steps: the paper's scale leaves W_hat near 0 on the DOA
    # the rule: the median of W_hat = 1 - exp(-a V_1) over safely converging samples is 1/2
    import torch

    from safedoa.truth.values import CONVERGED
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
    from safedoa.certificates.certfile import write_certificate
    from safedoa.certificates.grow import Growth
    from safedoa.certificates.pipeline import certify
    from safedoa.enclosures.network import load_model
    from safedoa.search.verify import Budget

    system = load_system(spec)
    model = tmp_path / "m.npz"
    # in 2-D 5 of the 40 guided rounds (the default; benchmarks/learner.py measures it): the mechanism, at a sixth of the time
    fewer = ["--set", "guided_rounds=5"] if system.n <= 2 else []
    out = run("train", spec, "--profile", "quick", *fewer, "--out", str(model))
    assert out.returncode == 0, out.stderr
    assert "chosen from the data" in out.stdout
    mlp = load_model(model, system.n)
    assert mlp.metadata["alpha_scale_auto"] and mlp.metadata["alpha_scale"] > 0
    grid = 101 if system.n == 2 else 25
    doa = safe_doa_grid(ValueFunctions(system), grid)  # simulated once, for the IoU and the areas
    ev = evaluate(system, mlp, grid=grid, doa=doa)
    assert ev["alpha"] == pytest.approx(mlp.metadata["alpha"])  # evaluate reads the scale from the model
    assert abs(ev["W0"]) <= 0.01, ev
    assert ev["best_iou"] >= FLOOR[spec.rsplit(":", 1)[1]], ev
    # a box budget, not a time limit: the same answer on a busy machine
    # 40000 cells: 200 per axis in 2-D, 34 in 3-D (benchmarks/learner.py grows on 400000)
    # in 3-D the (s) search reaches its counterexample at about 416000 boxes (benchmarks/learner.py)
    budget = Budget(boxes=300_000 if system.n <= 2 else 1_000_000)
    cert, leaves = certify(system, mlp, model_file=str(model), grid=grid, grow=Growth(cells=40_000),
                           budget=budget, quad_budget=budget, doa=doa)
    path = write_certificate(cert, leaves, tmp_path / "c.json")
    assert cert["verified"], cert.get("reason")
    if system.n == 3:  # the 3-D defaults' sampled rounds (issue 29: at least 50%; measured 69.5%, 45.7% without them)
        assert cert["areas"]["neural_coverage"] >= 0.5, cert["areas"]
    assert cert["areas"]["certified_coverage"] > cert["areas"]["quadratic_coverage"] + 0.2
    assert cert["areas"]["grown_outside_doa"] == 0 and cert["growth"]["grown_cells"] > 0
    # check re-validates it (the leaves of (s), bisected one coordinate at a time within a
    # budget, and the grown cells) in a process of its own, within 2 GB in 3-D too
    script = ("import resource, json; from safedoa.check import check_certificate; "
              f"r = check_certificate({str(path)!r}); "
              "print(json.dumps({'valid': r['valid'], 'rss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))")
    chk = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert chk.returncode == 0, chk.stderr
    res = json.loads(chk.stdout)
    assert res["valid"] and res["rss_kb"] < 2 * 1024 * 1024, res


def test_the_defaults_finish_in_4d_and_the_certificate_says_what_stopped_the_search(tmp_path):
    """`safedoa certify` on a 4-D user system with no budget option: the neural level search
    is bounded by the dimension's box count and stall rule (counts, no clock), and the
    certificate records the rule and what stopped the search (the growth is left out here:
    chapter 8 runs the whole default command; `benchmarks/growth.py` measures it)."""
    import math

    from safedoa.search.verify import Budget

    out = tmp_path / "c.json"
    r = run("certify", f"{HERE / 'user_systems.py'}:duffing4", "--out", out, "--no-grow", "--json")
    assert r.returncode in (0, 1), r.stderr
    cert = json.loads(out.read_text())
    b, default = cert["request"]["budget"], Budget.for_dimension(4)
    assert (b["boxes"], b["stall"]) == (default.boxes, default.stall) and b["stall"] > 0
    assert math.isinf(b["time_s"]) and "boxes" in b["rule"]
    s = cert["levels"]["searches"]["s"]
    assert s["budget_spent"] and s["stop"].startswith(("box budget", "stalled")), s["stop"]
    assert s["boxes"] <= b["boxes"] + Budget().batch
    q = cert["request"]["quadratic"]["budget"]  # the quadratic search's own count, not --max-boxes'
    assert (q["boxes"], q["stall"]) == (Budget.for_quadratic(4).boxes, 0) and q["boxes"] != b["boxes"]
