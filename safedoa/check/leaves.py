"""The evidence of leaves: the conditions rebuilt from the claim, the partition of X (x Theta)
by a condition's leaves, and the re-proof of every leaf by bisection within counted budgets.
The engine's twin is `safedoa.search.verify` (best-first branch and bound with CROWN).
"""
from __future__ import annotations

import numpy as np

from .functions import Checker
from .intervals import INF


def conditions(claim, n_g: int, box) -> dict:
    """(premise, conclusion) per condition: lists of (name, lo, hi, strict), from the levels
    of the claim (a `reader.Claim`, its relations discharged) and the statement's box X
    alone: (q) of the quadratic core (Section X-A), (a), (b), (c) of Section X-B, or (s) of
    the shell form, (L) of a Lyapunov core."""
    c2, w1, w2, eps = claim.c2, claim.w1, claim.w2, claim.eps
    n = len(box)
    safe = [(f"g{j}", -INF, 1.0, True) for j in range(n_g)]
    inside = [(f"f{i}", box[i][0], box[i][1], False) for i in range(n)]
    c1, cq = claim.c1, claim.c2_quadratic  # (q): c1 <= V_P <= c2 => V_P(f) - V_P <= -eps, g < 1
    out = {"q": ([("V", c1, cq, False)], [("dV", -INF, -claim.quadratic_eps, False)] + safe)}
    ly = claim.lyapunov
    if ly is not None:  # (L): a Lyapunov candidate's level, ours
        out["L"] = ([("V", cq, INF, False), ("L", -INF, ly.level, False)],
                    [("dL", -INF, -ly.eps, ly.eps == 0)] + safe + inside)
    if not claim.verified:
        return out
    c = [("dW", -INF, -eps, eps == 0)] + safe + inside
    if claim.form == "shell":  # (s): the shell form, ours
        return out | {"s": ([("V", c2, INF, False), ("W", -INF, w2, False)], c)}
    return out | {"a": ([("W", -INF, w1, False)], [("V", -INF, c2, False)]),
                  "b": ([("V", -INF, c2, False)], [("W", -INF, w2, False)]),
                  "c": ([("W", w1, w2, False)], c)}


def _holds(iv, lo, hi, strict):
    return ((iv.lo > lo) & (iv.hi < hi)) if strict else ((iv.lo >= lo) & (iv.hi <= hi))


def _impossible(iv, lo, hi, strict):
    return ((iv.hi <= lo) | (iv.lo >= hi)) if strict else ((iv.hi < lo) | (iv.lo > hi))


def partition_error(lo, hi, root_lo, root_hi, max_depth: int = 200) -> str | None:
    """None if the boxes (lo, hi) partition [root_lo, root_hi] exactly, else what is wrong.
    Descends from X one level at a time, all nodes of a level at once: a node is a leaf
    exactly (and then holds no other leaf), or is halved along its first coordinate whose
    midpoint separates all the leaves inside it, and each half holds a leaf."""
    if np.any(lo < root_lo) or np.any(hi > root_hi) or np.any(lo >= hi):
        return "a leaf box lies outside X or is empty"
    box = lambda k: f"{nlo[k].tolist()} .. {nhi[k].tolist()}"  # noqa: E731
    nlo, nhi = root_lo[None].astype(float), root_hi[None].astype(float)
    leaf, node = np.arange(len(lo)), np.zeros(len(lo), np.int64)  # leaves still open, their node
    for _ in range(max_depth * len(root_lo)):
        if len(nlo) == 0:
            return None
        count = np.bincount(node, minlength=len(nlo))
        if np.any(count == 0):
            return f"no leaf covers the box {box(int(np.argmin(count)))}"
        exact = np.all(lo[leaf] == nlo[node], 1) & np.all(hi[leaf] == nhi[node], 1)
        done = np.zeros(len(nlo), bool)
        done[node[exact]] = True
        if np.any(done & (count > 1)):
            return f"leaves overlap in the box {box(int(np.argmax(done & (count > 1))))}"
        open_ = ~done[node]
        leaf, node = leaf[open_], node[open_]
        mid = (nlo + nhi) / 2
        apart = (hi[leaf] <= mid[node]) | (lo[leaf] >= mid[node])  # (leaves, n)
        mixed = np.stack([np.bincount(node, ~apart[:, d], len(nlo)) for d in range(len(root_lo))], 1) > 0
        stuck = ~done & mixed.all(1)  # no coordinate separates the node's leaves
        if np.any(stuck):
            return f"leaves inside {box(int(np.argmax(stuck)))} are not a bisection of it"
        split = ~done
        d = np.argmin(mixed, 1)  # the first coordinate that separates a node's leaves
        parents = np.nonzero(split)[0]
        h1, l2 = nhi[parents].copy(), nlo[parents].copy()
        rows = np.arange(len(parents))
        h1[rows, d[parents]] = l2[rows, d[parents]] = mid[parents, d[parents]]
        nlo = np.stack([nlo[parents], l2], 1).reshape(-1, len(root_lo))  # children 2i, 2i + 1
        nhi = np.stack([h1, nhi[parents]], 1).reshape(-1, len(root_lo))
        rank = np.cumsum(split) - 1
        right = lo[leaf, d[node]] >= mid[node, d[node]]
        node = 2 * rank[node] + right
    return "partition deeper than the check allows"


CHUNK = 4096  # boxes `prove` bounds at a time


def prove(test, lo, hi, depth: int = 16, budget: int = 2048, chunk: int = CHUNK, tick=None):
    """Prove `test(lo, hi, own)` (a boolean per box; `own`: the index of the box each one
    was bisected from) on every box, bisecting a box it cannot decide along its widest side
    relative to its leaf, one coordinate at a time, up to `depth` times and `budget`
    sub-boxes per leaf. Memory stays bounded (depth first, at
    most `chunk` boxes bounded at a time). Returns the index of the first box not proved,
    or None. `tick(k)`, if given, is told each time k more boxes are proved (a progress bar)."""
    spent = np.zeros(len(lo), np.int64)
    for s in range(0, len(lo), chunk):
        stop = min(s + chunk, len(lo))
        stack = [(lo[s:stop], hi[s:stop], np.arange(s, stop), np.zeros(stop - s, int))]
        while stack:
            blo, bhi, own, dep = stack.pop()
            if len(blo) > chunk:
                stack.append((blo[chunk:], bhi[chunk:], own[chunk:], dep[chunk:]))
                blo, bhi, own, dep = blo[:chunk], bhi[:chunk], own[:chunk], dep[:chunk]
            bad = ~test(blo, bhi, own)
            if not bad.any():
                continue
            blo, bhi, own, dep = blo[bad], bhi[bad], own[bad], dep[bad]
            np.add.at(spent, own, 2)
            over = (dep >= depth) | (spent[own] > budget)
            if over.any():
                return int(own[over][0])
            d = np.argmax((bhi - blo) / (hi[own] - lo[own]), 1)
            rows = np.arange(len(blo))
            mid = (blo[rows, d] + bhi[rows, d]) / 2
            h1, l2 = bhi.copy(), blo.copy()
            h1[rows, d], l2[rows, d] = mid, mid
            stack.append((np.concatenate([blo, l2]), np.concatenate([h1, bhi]),
                          np.concatenate([own, own]), np.concatenate([dep, dep]) + 1))
        if tick:
            tick(stop - s)
    return None


def check_condition(checker: Checker, premise, conclusion, lo, hi, depth: int = 16, budget: int = 2048, tick=None):
    """Re-prove "premise impossible or conclusion holds" on every box; returns the index
    of the first leaf that could not be re-proved, or None."""
    cost = lambda lim: {"W": 1, "dW": 2}.get(lim[0], 0)  # noqa: E731  symbolic functions first
    premise, conclusion = sorted(premise, key=cost), sorted(conclusion, key=cost)

    def test(blo, bhi, own):
        """Each function is bounded only on the boxes still undecided when its turn comes."""
        ok = np.zeros(len(blo), bool)
        for name, a, b, strict in premise:
            idx = np.nonzero(~ok)[0]
            if len(idx):
                ok[idx] = _impossible(checker.bounds(name, blo[idx], bhi[idx]), a, b, strict)
        idx = np.nonzero(~ok)[0]
        for name, a, b, strict in conclusion:
            if len(idx):
                idx = idx[_holds(checker.bounds(name, blo[idx], bhi[idx]), a, b, strict)]
        ok[idx] = True
        return ok

    return prove(test, lo, hi, depth, budget, tick=tick)


# Leaves of a condition re-proved by one task on a cluster, a whole number of `prove`'s chunks:
# the parts then meet the same chunks in the same order as one process, and a refusal names
# the same first leaf.
LEAVES_PER_TASK = 24 * CHUNK


def check_leaves(checker: Checker, premise, conclusion, lo, hi, depth: int = 16, budget: int = 2048, tick=None,
                 cluster=None):
    """`check_condition` on the leaves [lo, hi], here or, with a `cluster`, in parts of at
    most `LEAVES_PER_TASK` leaves on its workers (the same proofs: each leaf is re-proved on
    its own, and the same verdict). Returns the index of the first leaf not re-proved, or None."""
    if cluster is None or len(lo) <= LEAVES_PER_TASK:
        return check_condition(checker, premise, conclusion, lo, hi, depth, budget, tick)
    on = cluster.scatter(checker)
    starts = range(0, len(lo), LEAVES_PER_TASK)
    items = [(on, premise, conclusion, lo[a:a + LEAVES_PER_TASK], hi[a:a + LEAVES_PER_TASK], depth, budget)
             for a in starts]
    bad = cluster.map(_leaves_part, items, sizes=[len(it[3]) for it in items], tick=tick, window=2 * cluster.workers)
    return next((a + k for a, k in zip(starts, bad) if k is not None), None)


def _leaves_part(checker, *args):
    with np.errstate(over="ignore", invalid="ignore"):  # as `check_certificate`, on a worker
        return check_condition(checker, *args)


