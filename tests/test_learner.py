"""The Zubov learner (Section IX): losses, targets, determinism, files, resume, quality."""
import json

import numpy as np
import pytest
import torch

from safedoa.enclosures.network import MLP, ModelFileError, load_model
from safedoa.learning.learner import (
    Settings,
    counterexamples,
    data_targets,
    evaluate,
    loss_terms,
    make_network,
    settings_for,
    train,
    value_functions,
)
from safedoa.problem.systems import load_system
from safedoa.truth.values import ValueFunctions, safe_doa_grid

VDP = load_system("van_der_pol")
TINY = Settings(hidden=(8, 8), collocation=512, data=64, epochs=3, batch=64, refine_rounds=2, refine_sample=4000,
                refine_copies=3, alpha_scale=1.0)


def test_losses_match_a_direct_evaluation():
    gen = torch.Generator().manual_seed(1)
    net = make_network(2, (6, 5), torch.float64, gen)
    mlp = MLP.from_module(net)
    x = torch.rand(50, 2, dtype=torch.float64, generator=gen) * 4 - 2
    z = torch.rand(20, 2, dtype=torch.float64, generator=gen) * 4 - 2
    s = TINY.replace(lambda_d=0.7, decrease_weight=0.3, decrease_margin=0.5)
    vf = value_functions(VDP, s)
    fx, xi, w_hat = VDP.f_torch(x), vf.xi(x), data_targets(VDP, s, z)
    with torch.no_grad():
        total, res, dat, zero, dec = loss_terms(net, x, fx, xi, z, w_hat, s)
    # the same quantities point by point, in plain float64
    W = lambda p: mlp.point(p)  # noqa: E731
    r = [W(a) - W(b) - c * (1 - W(b)) for a, b, c in zip(x.tolist(), fx.tolist(), xi.tolist())]
    d = [(W(p) - t) ** 2 for p, t in zip(z.tolist(), w_hat.tolist())]
    h = [max((W(b) - W(a)) / c + 0.5 * (1 - W(b)), 0) ** 2 for a, b, c in zip(x.tolist(), fx.tolist(), xi.tolist())]
    assert float(res) == pytest.approx(np.mean(np.square(r)), rel=1e-10)
    assert float(dat) == pytest.approx(np.mean(d), rel=1e-10)
    assert float(dec) == pytest.approx(np.mean(h), rel=1e-10, abs=1e-15)
    assert float(zero) == pytest.approx(W([0, 0]) ** 2, rel=1e-10)
    assert float(total) == pytest.approx(np.mean(np.square(r)) + 0.7 * np.mean(d) + W([0, 0]) ** 2 + 0.3 * np.mean(h), rel=1e-10)


def test_data_targets_follow_section_viii():
    s = settings_for(VDP)
    z = torch.tensor([[0.0, 0.0], [0.3, 0.2], [1.0, 1.0], [2.4, 3.4]], dtype=torch.float64)
    w = data_targets(VDP, s, z)
    assert w[0] == 0  # the origin
    V = ValueFunctions(VDP, alpha_scale=s.alpha_scale, mu=s.mu).V(z[1:2])
    assert float(w[1]) == pytest.approx(float(-torch.expm1(-V[0])), rel=1e-12) and w[1] < 1
    assert w[2] == 1  # inside the obstacle: leaves S
    assert w[3] == 1  # outside the safe DOA


def test_settings_refuse_unknown_or_bad_names():
    with pytest.raises(ValueError, match="unknown training setting.*epochz"):
        TINY.parse(["epochz=3"])
    with pytest.raises(ValueError, match="lr"):
        TINY.parse(["lr=-1"])
    assert TINY.parse(["hidden=4,4", "epochs=2"]).hidden == (4, 4)
    with pytest.raises(ValueError, match="unknown profile"):
        settings_for(VDP, "fast")


def test_training_is_deterministic_and_round_trips(tmp_path):
    a = train(VDP, TINY, seed=3, out=tmp_path / "a.npz", progress=False)
    b = train(VDP, TINY, seed=3, progress=False)
    c = train(VDP, TINY, seed=4, progress=False)
    assert all(np.array_equal(x, y) for x, y in zip(a.weights, b.weights))
    assert not np.array_equal(a.weights[0], c.weights[0])
    back = load_model(tmp_path / "a.npz", 2)
    assert all(np.array_equal(x, y) for x, y in zip(a.weights + a.biases, back.weights + back.biases))
    assert back.metadata["seed"] == 3 and back.metadata["settings"]["epochs"] == 3
    assert len(back.metadata["history"]) == 5 and "torch" in back.metadata["versions"]
    assert not (tmp_path / "a.npz.ckpt").exists()
    x = torch.rand(7, 2, dtype=torch.float64)
    assert torch.allclose(back(x), torch.tensor([back.point(p) for p in x.tolist()], dtype=torch.float64), atol=1e-12)


def test_interrupted_training_resumes_to_the_same_weights(tmp_path):
    out = tmp_path / "m.npz"
    out.write_bytes(b"previous model")

    def stop(epoch, history):
        if epoch == TINY.epochs + 1:  # inside the refinement rounds
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(VDP, TINY, seed=5, out=out, progress=False, callback=stop)
    assert out.read_bytes() == b"previous model"  # nothing half-written
    assert (tmp_path / "m.npz.ckpt").exists()
    with pytest.raises(ValueError, match="other settings, seed or system"):
        train(VDP, TINY, seed=6, out=out, resume=True, progress=False)
    resumed = train(VDP, TINY, seed=5, out=out, resume=True, progress=False)
    straight = train(VDP, TINY, seed=5, progress=False)
    assert all(np.array_equal(x, y) for x, y in zip(resumed.weights, straight.weights))
    assert len(resumed.metadata["history"]) == TINY.epochs + TINY.refine_rounds


def test_bad_model_files_are_refused(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match="not a readable"):
        load_model(tmp_path / "bad.npz")
    np.savez(tmp_path / "gap.npz", W0=np.ones((3, 2)), b0=np.ones(3), W2=np.ones((1, 3)), b2=np.ones(1))
    with pytest.raises(ModelFileError, match="lacks W1, b1"):
        load_model(tmp_path / "gap.npz")
    np.savez(tmp_path / "shape.npz", W0=np.ones((3, 2)), b0=np.ones(4), W1=np.ones((1, 3)), b1=np.ones(1))
    with pytest.raises(ModelFileError, match="does not match"):
        load_model(tmp_path / "shape.npz")
    np.savez(tmp_path / "four.npz", W0=np.ones((3, 4)), b0=np.ones(3), W1=np.ones((1, 3)), b1=np.ones(1))
    with pytest.raises(ModelFileError, match="takes 4 inputs, the system has 2"):
        load_model(tmp_path / "four.npz", 2)


def test_reference_networks_load(reference):
    for name, n, hidden in (("van_der_pol", 2, (30, 30)), ("two_machine", 2, (30, 30)), ("power_4d", 4, (50, 50))):
        m = load_model(reference / f"{name}.npz", n)
        assert m.hidden == hidden and np.isfinite(m.point(np.zeros(n)))


def test_quick_training_improves_agreement_with_the_true_doa(vdp_model):
    s = settings_for(VDP, "quick")
    doa = safe_doa_grid(ValueFunctions(VDP), 101)
    untrained = MLP.from_module(make_network(2, s.hidden, torch.float64, torch.Generator().manual_seed(0)))
    trained, _ = vdp_model  # train(VDP, s, seed=0), shared with the other tests and the book
    before = evaluate(VDP, untrained, s, grid=101, doa=doa)
    after = evaluate(VDP, trained, s, grid=101, doa=doa)
    assert after["best_iou"] > before["best_iou"] + 0.3
    assert after["best_iou"] > 0.7
    assert after["residual_mean"] < before["residual_mean"]


def test_targets_stop_simulating_at_the_cap_with_the_same_values():
    """Above mu V = 40 the target is 1 however the trajectory ends, so data_targets stops
    there (ValueFunctions.simulate's cap): the targets are those of the full simulation,
    bit for bit, and on the two-machine system (whose trajectories past the saddle run off
    for thousands of steps) far fewer steps are simulated."""
    from safedoa.truth.values import CAPPED, CONVERGED

    tm = load_system("two_machine")
    s = settings_for(tm, "quick")
    z = torch.from_numpy(np.random.default_rng(0).uniform(tm.lo, tm.hi, (600, 2)))
    full, capped = (value_functions(tm, s).simulate(z, cap=c) for c in (float("inf"), s.mu * s.c_max))
    target = lambda sim: torch.where((sim.outcome == CONVERGED) & (sim.V <= s.mu * s.c_max),  # noqa: E731
                                     -torch.expm1(-sim.V), torch.ones_like(sim.V))
    assert torch.equal(target(full), target(capped)) and torch.equal(target(capped), data_targets(tm, s, z))
    assert (capped.outcome == CAPPED).sum() > 20 and int(capped.steps.sum()) < int(full.steps.sum()) / 2
    assert "sum above the cap" not in full.counts()  # no cap, no such outcome


def test_refinement_rounds_remove_sampled_counterexamples_of_condition_c(tmp_path):
    """The refinement rounds train on the points where W_N breaks the conclusion of (c): on a
    fresh sample, fewer such points remain than in the same network before them (the
    epochs before refinement draw the same random numbers, so `refine_rounds=0` is that
    network, and the snapshot `before_refinement` that training writes is it too)."""
    s = settings_for(VDP, "quick").replace(collocation=20_000, epochs=8, refine_rounds=3, refine_sample=50_000,
                                           refine_max=2500, refine_copies=20)
    before = train(VDP, s.replace(refine_rounds=0), seed=0, progress=False)
    after = train(VDP, s, seed=0, progress=False, before_refinement=tmp_path / "plain.npz")
    snapshot = load_model(tmp_path / "plain.npz", 2)
    assert all(np.array_equal(a, b) for a, b in zip(snapshot.weights + snapshot.biases, before.weights + before.biases))
    as_saved = lambda m: json.loads(json.dumps(m))  # noqa: E731  (a model file keeps lists, not tuples)
    assert as_saved(snapshot.metadata["settings"]) == as_saved(before.metadata["settings"])
    assert as_saved(snapshot.metadata["history"]) == as_saved(before.metadata["history"])
    rounds = after.metadata["history"][s.epochs:]
    assert len(rounds) == 3 and all(r["counterexamples_decrease"] > 0 for r in rounds[:1])
    every = s.replace(refine_max=10**9)  # counted, not capped at refine_max
    counts = [counterexamples(VDP, m.module(torch.float32), every, torch.Generator().manual_seed(9))[2]
              for m in (before, after)]
    assert counts[1]["decrease"] < counts[0]["decrease"] / 2, counts
    assert counts[1]["unsafe"] <= counts[0]["unsafe"], counts
    # a round's points are what they claim: below refine_level, and short of the decrease or unsafe
    xd, xu, found = counterexamples(VDP, before.module(torch.float32), s.replace(refine_jitter=0.0, refine_copies=1),
                                    torch.Generator().manual_seed(9))
    with torch.no_grad():
        w, wf = before(xd), before(VDP.f_torch(xd))
        xi = value_functions(VDP, s).xi(xd)
        assert bool(((wf - w) / xi + s.decrease_margin * (1 - wf) > 0).all() and (w < s.refine_level).all())
        assert bool(((VDP.g_torch(xu) >= 1) | ~VDP.in_box(VDP.f_torch(xu))).all() and (before(xu) < s.refine_level).all())


def test_our_adam_is_torchs():
    """The flat-vector Adam of training takes torch.optim.Adam's steps (same update, same
    defaults), and its state round-trips through a checkpoint."""
    from safedoa.learning.learner import Adam

    nets = [make_network(2, (7, 5), torch.float64, torch.Generator().manual_seed(0)) for _ in range(2)]
    ours, theirs = Adam(nets[0].parameters(), lr=1e-2), torch.optim.Adam(nets[1].parameters(), lr=1e-2)
    x = torch.randn(50, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    for step in range(30):
        for net, opt in zip(nets, (ours, theirs)):
            opt.zero_grad()
            net(x).pow(3).mean().backward()
            opt.step()
        if step == 10:  # a resumed optimizer goes on as the original would
            state = ours.state_dict()
            ours = Adam(nets[0].parameters(), lr=1e-2)
            ours.load_state_dict(state)
    for a, b in zip(nets[0].parameters(), nets[1].parameters()):
        assert torch.allclose(a, b, rtol=1e-10, atol=1e-12)


def test_guided_rounds_raise_the_certified_level_and_resume(tmp_path):
    """The rounds guided by the verifier (on by default for user systems in 2-D): each round's
    history records the level w2 that the shell form's search certifies, training keeps the
    network whose certified core is largest, that network certifies a level well above the
    first round's at the full budget, and an interrupted run inside the rounds resumes to the
    same weights."""
    from pathlib import Path

    from safedoa.certificates.certificate import find_shell_level
    from safedoa.certificates.quadratic import quadratic_certificate
    from safedoa.search.verify import Budget

    poly = load_system(f"{Path(__file__).parent / 'user_systems.py'}:poly")
    s = settings_for(poly, "quick").replace(collocation=20_000, epochs=8, guided_rounds=6, guided_steps=300,
                                            guided_boxes=10_000)
    three = load_system(f"{Path(__file__).parent / 'user_systems.py'}:three")
    assert [settings_for(m, "quick").guided_rounds for m in (poly, VDP, three)] == [40, 0, 0]
    # in 3-D sampled rounds without the decrease term instead (tests/test_user_systems.py measures them)
    assert (settings_for(three, "quick").refine_rounds, settings_for(three, "quick").refine_weight) == (5, 0.0)
    out = tmp_path / "m.npz"

    def stop(epoch, history):
        if epoch == s.epochs + 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(poly, s, out=out, progress=False, callback=stop)
    resumed = train(poly, s, out=out, resume=True, progress=False)
    straight = train(poly, s, progress=False)
    assert all(np.array_equal(a, b) for a, b in zip(resumed.weights, straight.weights))
    rounds = straight.metadata["history"][s.epochs:]
    assert len(rounds) == 6 and all("w2" in r and r["counterexamples_decrease"] > 0 for r in rounds), rounds
    w2 = [r["w2"] for r in rounds]
    # the network kept is the one whose certified core (share of X on a grid) is largest
    assert straight.metadata["guided_core"] == max([r["core"] for r in rounds] + [straight.metadata["guided_last_core"]])
    quad = quadratic_certificate(poly)
    final = find_shell_level(poly, straight, quad.P, quad.c2, budget=Budget(boxes=300_000)).w2
    assert final > w2[0] + 0.2, (w2, final)  # measured: 0.20 -> 0.61 (with guided_weight 0 no round passed 0.37)
