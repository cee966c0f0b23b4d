"""Branch and bound on Dask workers: the root box cut into pieces, one task per piece.

A condition holds on X exactly when it holds on every piece of a partition of X, and

    c* = inf{fn(x) : premise(x), conclusion fails at x} = min over the pieces of their c*,

so each piece is searched on its own (`verify.level_search`, `verify.verify`) and the
answers merge: the certified lower bound is the smallest piece's lower bound, the upper
bound the smallest counterexample's level, the leaves the union of the pieces' leaves (a
partition of X that proves the condition at the merged level, since a leaf that proves it at
a piece's level proves it at any lower one). While they run, the pieces share their best
upper bound through a `distributed.Variable`: a piece prunes every box whose lower bound of
fn reaches it, as the in-process search does with its own. Sharing only prunes; the bound
is backed by a counterexample that the driver re-checks before it reports it.

Where the work runs is a `safedoa.search.cluster.Cluster`: a local `distributed.LocalCluster` by
default, or the user's own cluster given its scheduler's address. A worker lost during a run has its pieces
recomputed by Dask (a task is only dropped after `distributed.scheduler.allowed-failures`
losses, and then the search fails, saying so): nothing is silently left out. The pieces'
answers depend on when they see each other's bounds, so a distributed level agrees with the
in-process one to the search's tolerance, not to the last digit; the book runs in-process.
"""
from __future__ import annotations

import dataclasses
import math
import time
import uuid

import numpy as np
import torch
from tqdm import tqdm

from .verify import FALSIFIED, UNKNOWN, VERIFIED, Budget, Condition, LevelResult, Result, Stats, strictly_below
from .verify import level_search as _level_search
from .verify import verify as _verify


def pieces(lo, hi, k: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """k boxes that partition [lo, hi]: the largest piece (relative to the root box) is halved
    along its widest relative side until there are k (deterministic)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    scale = np.where(hi > lo, hi - lo, 1.0)
    out = [(lo.copy(), hi.copy())]
    while len(out) < k:
        i = max(range(len(out)), key=lambda j: (np.prod((out[j][1] - out[j][0]) / scale), -j))
        a, b = out.pop(i)
        d = int(np.argmax((b - a) / scale))
        mid = (a[d] + b[d]) / 2
        left_hi, right_lo = b.copy(), a.copy()
        left_hi[d], right_lo[d] = mid, mid
        out[i:i] = [(a, left_hi), (right_lo, b)]
    return out


class SharedUpper:
    """The best upper bound of a distributed level search and its counterexample, in a
    `distributed.Variable` (value, point). `offer` keeps the smaller of the two; a race may
    briefly keep the larger one, which only prunes less: each piece offers its own again.
    `get` asks the scheduler at most every `every` seconds (a round trip each) and otherwise
    returns the value it last saw, or its own offer if that is lower."""

    def __init__(self, name: str, every: float = 0.25):
        from distributed import Variable

        self.var, self.every = Variable(name), every
        self.seen, self.when = math.inf, -math.inf

    def get(self) -> float:
        if time.monotonic() - self.when >= self.every:
            self.seen, self.when = min(self.seen, float(self.var.get()[0])), time.monotonic()
        return self.seen

    def offer(self, value: float, point):
        if value < float(self.var.get()[0]):
            self.var.set((float(value), list(point)))
        self.seen = min(self.seen, float(value))


def _piece(cond: Condition, lo, hi) -> Condition:
    return Condition(cond.functions, lo, hi, cond.premise, cond.conclusion, cond.name)


def _on_worker(threads: int):
    torch.set_num_threads(threads)
    from distributed import get_worker

    return get_worker().address


def _level_task(cond, lo, hi, fn, cap, rel_tol, abs_tol, budget, seed, record_leaves, name, threads):
    where = _on_worker(threads)
    t = time.perf_counter()
    r = _level_search(_piece(cond, lo, hi), fn, cap, rel_tol, budget, seed=seed,
                      record_leaves=record_leaves, abs_tol=abs_tol, shared=SharedUpper(name))
    return r, {"boxes": r.stats.boxes, "seconds": time.perf_counter() - t, "worker": where}


def _verify_task(cond, lo, hi, budget, seed, record_leaves, threads):
    where = _on_worker(threads)
    t = time.perf_counter()
    r = _verify(_piece(cond, lo, hi), budget, record_leaves=record_leaves, seed=seed)
    return r, {"boxes": r.stats.boxes, "seconds": time.perf_counter() - t, "worker": where}


def _add(stats: Stats, other: Stats):
    for k in ("boxes", "batches", "bound_s", "search_s", "split_s"):
        setattr(stats, k, getattr(stats, k) + getattr(other, k))


def _join(leaf_boxes: list):
    parts = [b for b in leaf_boxes if b is not None]
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3)) if parts else None


def _run(cluster, task, cond, boxes, args, desc, progress, on_result=None):
    """Submit one task per piece and gather (result, piece info) in piece order; `on_result`
    may return True to stop early (the other pieces are cancelled)."""
    from distributed import as_completed

    client = cluster.client
    shared_cond = client.scatter(cond, broadcast=True, hash=False)
    futures = [client.submit(task, shared_cond, a, b, *args, cluster.threads, pure=False) for a, b in boxes]
    index = {f.key: i for i, f in enumerate(futures)}
    out = [None] * len(futures)
    bar = tqdm(total=len(futures), desc=desc, unit="piece", disable=not progress)
    try:
        for fut in as_completed(futures):
            r, info = fut.result()
            i = index[fut.key]
            out[i] = (r, info | {"lo": boxes[i][0].tolist(), "hi": boxes[i][1].tolist()})
            bar.update(1)
            if on_result is not None and on_result(r):
                client.cancel([f for f in futures if not f.done()])
                break
    finally:
        bar.close()
    return out


def level_search(cond: Condition, fn: str, cap: float, budget: Budget, rel_tol: float = 1e-3,
                 progress: bool = False, seed: int = 0, record_leaves: bool = True,
                 abs_tol: float = 0.0) -> LevelResult:
    """`verify.level_search` over the pieces of the root box, on `budget.cluster` (see the
    module docstring). The budget's limits bound each piece. The result's `pieces` lists, per piece, its
    box, the boxes it processed, its seconds and its worker."""
    from distributed import Variable

    t0 = time.perf_counter()
    cluster, budget = budget.cluster, dataclasses.replace(budget, cluster=None)
    name = f"safedoa-upper-{uuid.uuid4().hex}"
    var = Variable(name, client=cluster.client)
    var.set((float(cap), None))
    boxes = pieces(cond.lo, cond.hi, cluster.pieces)
    try:
        done = _run(cluster, _level_task, cond, boxes,
                    (fn, cap, rel_tol, abs_tol, budget, seed, record_leaves, name),
                    f"level of {fn} on {len(boxes)} pieces", progress)
        final, point = var.get()
    finally:
        var.delete()
    results = [r for r, _ in done]
    stats = Stats()
    for r in results:
        _add(stats, r.stats)
    upper, best = float(cap), None
    for r in results:
        if r.counterexample is not None and r.upper < upper:
            upper, best = r.upper, r.counterexample
    # a bound offered by a piece whose worker was lost and whose rerun did not find it again
    if point is not None and final < upper and cond.violates(point):
        upper, best = float(cond.functions[fn].point(point)), point
    lower = min(min(r.lower for r in results), strictly_below(upper))
    stats.total_s = time.perf_counter() - t0
    return LevelResult(fn, lower, upper, best, capped=best is None, stats=stats,
                      iterations=sum(r.iterations for r in results), leaves=sum(r.leaves for r in results),
                      min_margin=min(r.min_margin for r in results),
                      leaf_boxes=_join([r.leaf_boxes for r in results]) if record_leaves else None,
                      budget_spent=any(r.budget_spent for r in results),
                      stop="; ".join(sorted({r.stop for r in results})),
                      pieces=[info for _, info in done])


def verify(cond: Condition, budget: Budget, progress: bool = False, record_leaves: bool = True,
           seed: int = 0) -> Result:
    """`verify.verify` over the pieces of the root box, on `budget.cluster`: verified when
    every piece is, falsified (the other pieces cancelled) as soon as one is, else unknown.
    The budget's limits bound each piece."""
    t0 = time.perf_counter()
    cluster, budget = budget.cluster, dataclasses.replace(budget, cluster=None)
    boxes = pieces(cond.lo, cond.hi, cluster.pieces)
    done = _run(cluster, _verify_task, cond, boxes, (budget, seed, record_leaves),
                f"{cond.name} on {len(boxes)} pieces", progress,
                on_result=lambda r: r.status == FALSIFIED)
    finished = [d for d in done if d is not None]
    results, work = [r for r, _ in finished], [info for _, info in finished]
    stats = Stats()
    for r in results:
        _add(stats, r.stats)
    stats.total_s = time.perf_counter() - t0
    leaves = sum(r.leaves for r in results)
    margin = min((r.min_margin for r in results), default=math.inf)
    falsified = [r for r in results if r.status == FALSIFIED]
    if falsified:
        r = falsified[0]
        if not cond.violates(r.counterexample):  # re-checked on the driver too
            raise RuntimeError(f"{cond.name}: a worker's counterexample {r.counterexample} does not re-check")
        return Result(FALSIFIED, cond.name, leaves, margin, counterexample=r.counterexample,
                      values=cond.point_values(r.counterexample), stats=stats, pieces=work)
    if any(r.status == UNKNOWN for r in results):
        reasons = sorted({r.reason for r in results if r.status == UNKNOWN})
        return Result(UNKNOWN, cond.name, leaves, margin, open_boxes=sum(r.open_boxes for r in results),
                      reason="; ".join(reasons), stats=stats, pieces=work)
    return Result(VERIFIED, cond.name, leaves, margin, stats=stats, pieces=work,
                  leaf_boxes=_join([r.leaf_boxes for r in results]) if record_leaves else None)
