"""Branch and bound on a 2-worker Dask local cluster: the same certified levels as in this
process (to the searches' tolerance), leaves that partition X and that `check` accepts, the
growth's cells unchanged, and a lost worker's pieces redone rather than dropped."""
import os
import signal
import threading
import time

import numpy as np
import pytest

from safedoa.certificates.certfile import write_certificate
from safedoa.certificates.grow import Growth
from safedoa.certificates.pipeline import certify
from safedoa.certificates.quadratic import best_c1, c2_max, lyapunov_matrix, quadratic_condition
from safedoa.check import check_certificate, partition_error
from safedoa.problem.systems import load_system, van_der_pol_mu
from safedoa.search.cluster import Cluster
from safedoa.search.distributed import pieces
from safedoa.search.verify import FALSIFIED, VERIFIED, Budget, Limit, level_search, verify

VDP = load_system("van_der_pol")


@pytest.fixture(scope="module")
def cluster():
    with Cluster.start(workers=2, pieces=8) as c:
        yield c


def _quadratic(system):
    """(q) of the system's P (at Theta's centre with disturbances, on X x Theta there), with
    the nominal system's c1, and the largest level of V_P in X."""
    P = lyapunov_matrix(system.nominal().A)
    c1, _ = best_c1(system.nominal(), P)
    return quadratic_condition(system, P, c1, 1e-4), c2_max(P, system.lo, system.hi)


def test_pieces_partition_the_box():
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 4.0, 3.0])
    for k in (1, 2, 5, 8):
        p = pieces(lo, hi, k)
        assert len(p) == k
        assert partition_error(np.array([a for a, _ in p]), np.array([b for _, b in p]), lo, hi) is None


@pytest.mark.parametrize("system", [VDP, van_der_pol_mu(0.2)], ids=["nominal", "disturbances"])
def test_a_level_search_on_two_workers_agrees_with_the_in_process_one(cluster, system):
    """The level search split over the workers; with disturbances on boxes of X x Theta."""
    cond, cap = _quadratic(system)
    here = level_search(cond, "V", cap, rel_tol=1e-3)
    there = level_search(cond, "V", cap, rel_tol=1e-3, budget=Budget(cluster=cluster))
    assert abs(there.lower - here.lower) <= 1e-3 * here.upper, (there.lower, here.lower)
    assert cond.violates(there.counterexample) and len(there.counterexample) == len(system.axes)
    assert there.lower < there.upper == cond.functions["V"].point(there.counterexample)
    lo, hi, kind = there.leaf_boxes
    assert partition_error(lo, hi, *system.X_Theta) is None
    assert len(there.pieces) == 8 and sum(p["boxes"] for p in there.pieces) == there.stats.boxes
    assert {p["worker"] for p in there.pieces} <= set(cluster.client.scheduler_info()["workers"])


def test_verify_on_two_workers_finds_the_counterexample_above_the_level(cluster):
    cond, cap = _quadratic(VDP)
    here = level_search(cond, "V", cap, rel_tol=1e-3, record_leaves=False)
    budget = Budget(cluster=cluster)
    below = verify(cond.with_premise(Limit("V", hi=here.lower)), budget)
    assert below.status == VERIFIED
    assert partition_error(*below.leaf_boxes[:2], VDP.lo, VDP.hi) is None
    above = verify(cond.with_premise(Limit("V", hi=1.05 * here.upper)), budget)
    assert above.status == FALSIFIED and cond.violates(above.counterexample)


def test_a_certificate_on_two_workers_is_checked_and_matches(tmp_path, vdp_model, cluster):
    mlp, model = vdp_model
    common = dict(model_file=str(model), grid=101, grow=Growth(cells=40_000, steps=8))
    here, _ = certify(VDP, mlp, **common)
    cert, leaves = certify(VDP, mlp, budget=Budget(cluster=cluster), **common)
    assert cert["verified"] and here["verified"]
    assert abs(cert["c2"] - here["c2"]) <= 1e-3 * here["c2"] and abs(cert["w2"] - here["w2"]) <= 1e-3
    if cert["c2"] == here["c2"] and cert["w2"] == here["w2"]:  # same core: the same cells
        assert cert["growth"]["grown_cells"] == here["growth"]["grown_cells"]
    report = check_certificate(write_certificate(cert, leaves, tmp_path / "vdp.json"))
    assert report["valid"], report


def test_check_on_two_workers_gives_the_verdicts_and_reasons_of_one_process(tmp_path, vdp_model, cluster,
                                                                            monkeypatch):
    """`check_certificate(cluster=...)`: the leaves and the cells re-proved in parts on the
    workers (parts of 500 leaves and 300 cells here, so that every condition and round is
    cut), the same report as in this process; a certificate with a cell's steps lowered is
    refused on the workers with the same reason, naming the same cell."""
    import json

    from safedoa.check import cells, leaves, sha256

    monkeypatch.setattr(leaves, "LEAVES_PER_TASK", 500)
    monkeypatch.setattr(cells, "CELLS_PER_TASK", 300)
    mlp, model = vdp_model
    cert, leaves = certify(VDP, mlp, model_file=str(model), grid=101, grow=Growth(cells=40_000, steps=8))
    path = write_certificate(cert, leaves, tmp_path / "vdp.json")
    here, there = check_certificate(path), check_certificate(path, cluster=cluster)
    drop = lambda r: {k: v for k, v in r.items() if k != "times"}  # noqa: E731
    assert here["valid"] and drop(here) == drop(there)
    assert max(r["leaves"] for r in here["conditions"].values()) > 2 * 500 and here["cells"]["cells"] > 2 * 300
    from command import run  # safedoa ARGS in this process (tests/command.py)

    r = run("check", str(path), "--workers", "2", "--json")
    assert r.returncode == 0 and json.loads(r.stdout)["workers"] == 2, r.stderr
    assert drop(json.loads(r.stdout)) == drop(here) | {"workers": 2}
    r = run("check", str(path), "--workers", "0")
    assert r.returncode == 2 and "must be positive" in r.stderr
    from safedoa.base.threads import cores
    from safedoa.cli import certificates

    assert json.loads(run("check", str(path), "--json").stdout)["workers"] == 1  # small: in this process
    monkeypatch.setattr(certificates, "CHECK_ALONE", 100)  # the default's threshold, below this certificate's work
    assert json.loads(run("check", str(path), "--json").stdout)["workers"] == min(2, len(cores()))
    data = dict(np.load(tmp_path / "vdp.leaves.npz"))
    late = int(np.argmax(data["cells_steps"]))
    data["cells_steps"][late] = 1  # its enclosure does not reach the region in one step
    np.savez(tmp_path / "vdp.leaves.npz", **data)
    meta = json.loads(path.read_text())
    meta["leaves_sha256"] = sha256(tmp_path / "vdp.leaves.npz")
    path.write_text(json.dumps(meta))
    here, there = check_certificate(path), check_certificate(path, cluster=cluster)
    assert not here["valid"] and "not re-proved" in here["cells"]["reason"]
    assert drop(here) == drop(there)


@pytest.mark.parametrize("system", [VDP, van_der_pol_mu(0.2)], ids=["nominal", "disturbances"])
def test_growth_on_two_workers_gives_the_cells_of_one_process(cluster, system):
    """The bounding stage split over the workers, the rounds here: the same cells, rounds,
    steps and splits, in the same order, as the growth in this process; with disturbances
    too (mu in [0.8, 1.2], a fresh mu at every step on the workers as here)."""
    from safedoa.certificates.grow import Core, grow_region
    from safedoa.certificates.quadratic import quadratic_certificate

    q = quadratic_certificate(system)
    settings = Growth(cells=4_000, steps=8, split=1)
    here = grow_region(system, Core(q.P, q.c2), settings)
    there = grow_region(system, Core(q.P, q.c2), settings, cluster=cluster)
    assert here.cells.grown() > 0 and here.summary()["cells_per_split"][1] > 0
    for a, b in zip(here.arrays(), there.arrays()):
        assert np.array_equal(a, b)
    assert here.per_round == there.per_round and len(there.times["parts_s"]) == 2 * cluster.pieces


def test_a_networks_tables_on_two_workers_are_those_of_one_process(cluster):
    """The compositional certificate's tables, one task per block on the workers: the same
    numbers as in this process, so the same certified points."""
    from safedoa.certificates import compose
    from safedoa.problem.systems import oscillator_ring as ring

    s = ring(3)
    here = compose.certify(s, own_bins=40, nb_bins=4, cells=64, progress=False)
    there = compose.certify(s, own_bins=40, nb_bins=4, cells=64, progress=False, cluster=cluster)
    assert all(np.array_equal(a, b) for a, b in zip(here.table, there.table, strict=True))
    x = np.random.default_rng(4).uniform(s.lo, s.hi, (3000, s.n)) * 0.3
    assert np.array_equal(here.member(x), there.member(x)) and here.member(x).any()


def test_a_networks_invariant_sets_on_two_workers_are_those_of_one_process(cluster):
    """The nested invariant sets (safedoa.certificates.cascade), one task per block on the
    workers: the same masks and hand-overs as in this process, so the same certified points."""
    from safedoa.certificates import cascade
    from safedoa.problem.systems import oscillator_ring as ring

    s = ring(3)
    here = cascade.certify(s, cells=120, band=1, progress=False)
    there = cascade.certify(s, cells=120, band=1, progress=False, cluster=cluster)
    for a, b in zip(here.sets, there.sets, strict=True):
        assert all(np.array_equal(u, v) for ru, rv in zip(a, b) for u, v in zip(ru, rv) if u is not None)
    assert all(np.array_equal(a, b) for a, b in zip(here.cov, there.cov, strict=True))
    x = np.random.default_rng(5).uniform(s.lo, s.hi, (3000, s.n)) * 0.3
    assert np.array_equal(here.member(x), there.member(x)) and here.member(x).any()


def test_a_lost_worker_has_its_pieces_redone(cluster):
    """Kill one worker's process while the pieces run: Dask recomputes its pieces on the
    worker that is left (and on the one its nanny restarts), and the answer is the same."""
    system = load_system("two_machine")
    cond, cap = _quadratic(system)
    budget = Budget(boxes=150_000, cluster=cluster)
    ref = level_search(cond, "V", cap, rel_tol=1e-6, budget=budget, record_leaves=False)
    client = cluster.client
    out = {}
    run = threading.Thread(target=lambda: out.update(r=level_search(cond, "V", cap, rel_tol=1e-6, budget=budget)))
    run.start()
    victim, deadline = None, time.monotonic() + 60
    while victim is None and time.monotonic() < deadline:
        busy = [w for w, tasks in client.processing().items() if tasks]
        victim = busy[0] if busy else None
        time.sleep(0.05)
    assert victim is not None, "no piece started"
    time.sleep(0.3)
    pid = client.run(os.getpid, workers=[victim])[victim]
    os.kill(pid, signal.SIGKILL)  # its nanny starts a new worker; the scheduler reassigns its pieces
    run.join(300)
    r = out["r"]
    assert victim not in client.scheduler_info()["workers"]  # it did die
    assert abs(r.lower - ref.lower) <= 1e-3 * ref.upper, (r.lower, ref.lower)
    assert len(r.pieces) == 8 and partition_error(*r.leaf_boxes[:2], system.lo, system.hi) is None
    assert r.counterexample is None or cond.violates(r.counterexample)


def test_the_command_line_splits_a_search_over_workers_and_refuses_bad_counts():
    import json

    from command import run  # safedoa ARGS in this process (tests/command.py)

    def quadratic(*extra):
        return run("quadratic", "van_der_pol", "--json", *extra)

    here, there = quadratic(), quadratic("--workers", "2", "--pieces", "4")
    assert here.returncode == 0 and there.returncode == 0, there.stderr
    a, b = json.loads(here.stdout), json.loads(there.stdout)
    assert abs(a["c2"] - b["c2"]) <= 1e-3 * a["c2_upper"]
    for bad in (("--workers", "0"), ("--pieces", "0", "--workers", "1"), ("--max-boxes", "0")):
        r = quadratic(*bad)
        assert r.returncode == 2 and "must be positive" in r.stderr, (bad, r.stderr)


def test_a_local_cluster_leaves_this_process_environment_alone():
    """distributed's LocalCluster sets OMP_NUM_THREADS=1 (and more) in the process that starts
    it; later kernels and subprocesses (nbval's) would then run torch on one thread."""
    before = dict(os.environ)
    with Cluster.start(workers=1) as cluster:
        assert dict(os.environ) == before
        # nor do its workers trim memory at every free (Dask's default, 3.4x slower here)
        assert set(cluster.client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_")).values()) == {None}
    assert dict(os.environ) == before
