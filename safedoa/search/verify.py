"""One branch-and-bound engine for every certificate condition (paper Section X).

A condition reads: for all x in the box [lo, hi],

    premise(x)  =>  conclusion(x),

where premise and conclusion are conjunctions of `Limit`s, "lo <= h(x) <= hi" on a named
bounded function h (see `safedoa.enclosures.bounds`). The engine splits the box (input splitting, as
alpha-beta-CROWN does for low-dimensional inputs), in batches, in float64:

- a box is *closed* when the premise is impossible on it or the conclusion holds on all of it
  (from rigorous enclosures); every closed box is recorded as a leaf with its reason;
- the centre and a random point of every open box are tried; a point where the premise holds
  and the conclusion fails, re-checked by plain float64 evaluation, is a counterexample;
- otherwise the box is split in two along its widest side (relative to the root box).

`verify` answers `verified`, `falsified` or `unknown` (budget spent). `level_search` finds the
largest level c of one function h for which "premise and h(x) <= c => conclusion" holds, as
one best-first branch and bound on c* = inf{h(x) : premise(x), conclusion fails at x}: it
returns a certified lower bound (every failing point has h >= it), a counterexample-backed
upper bound and their gap, with no restarts. `bisection` is the paper's method (verify at the
midpoint, restart), kept for comparison.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from ..base.defaults import BOXES, DEFAULT_BOXES, DEFAULT_STALL, QUAD_BOXES, by_dimension

VERIFIED, FALSIFIED, UNKNOWN = "verified", "falsified", "unknown"


class VerificationError(ValueError):
    """A malformed condition (empty box, unknown function, NaN limits...)."""


@dataclass(frozen=True)
class Limit:
    """lo <= h(x) <= hi for the function named `fn`; `strict` makes both sides strict."""

    fn: str
    lo: float = -math.inf
    hi: float = math.inf
    strict: bool = False

    def holds(self, v):
        """At points (tensor of values): does the limit hold?"""
        if self.strict:
            return (v > self.lo) & (v < self.hi)
        return (v >= self.lo) & (v <= self.hi)

    def holds_on(self, L, U):
        """On boxes with enclosure [L, U]: does it hold everywhere? (NaN: no.)"""
        if self.strict:
            return (L > self.lo) & (U < self.hi)
        return (L >= self.lo) & (U <= self.hi)

    def impossible_on(self, L, U):
        """On boxes: does it fail everywhere?"""
        if self.strict:
            return (U <= self.lo) | (L >= self.hi)
        return (U < self.lo) | (L > self.hi)

    def slack(self, L, U):
        """How far inside the limit the enclosure lies (>= 0 when it holds on the box)."""
        return torch.minimum(L - self.lo, self.hi - U)

    def __str__(self):
        op = "<" if self.strict else "<="
        parts = []
        if self.lo > -math.inf:
            parts.append(f"{self.lo:.10g} {op}")
        parts.append(self.fn)
        if self.hi < math.inf:
            parts.append(f"{op} {self.hi:.10g}")
        return " ".join(parts)


@dataclass(frozen=True)
class Condition:
    """For all x in [lo, hi]: all(premise) => all(conclusion)."""

    functions: dict
    lo: np.ndarray
    hi: np.ndarray
    premise: tuple
    conclusion: tuple
    name: str = "condition"

    def __post_init__(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "premise", tuple(self.premise))
        object.__setattr__(self, "conclusion", tuple(self.conclusion))
        if lo.shape != hi.shape or lo.ndim != 1 or lo.size == 0:
            raise VerificationError(f"{self.name}: box bounds must be two vectors of one length")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise VerificationError(f"{self.name}: box bounds must be finite, got {lo}, {hi}")
        if np.any(lo > hi):
            raise VerificationError(f"{self.name}: the box is empty (lo > hi in coordinate {int(np.argmax(lo > hi))})")
        if not self.conclusion:
            raise VerificationError(f"{self.name}: no conclusion to verify")
        for lim in self.premise + self.conclusion:
            if lim.fn not in self.functions:
                raise VerificationError(
                    f"{self.name}: limit '{lim}' refers to unknown function {lim.fn!r} "
                    f"(known: {', '.join(self.functions)})")
            if math.isnan(lim.lo) or math.isnan(lim.hi):
                raise VerificationError(f"{self.name}: limit on {lim.fn} has a NaN level")

    def with_premise(self, *extra: Limit) -> "Condition":
        return Condition(self.functions, self.lo, self.hi, self.premise + extra, self.conclusion, self.name)

    # point checks, in plain float64 arithmetic, independent of the batched code
    def point_values(self, x) -> dict:
        return {name: self.functions[name].point(x) for name in self.used()}

    def violates(self, x) -> bool:
        """Premise holds and the conclusion fails at x (plain float64 evaluation)."""
        v = self.point_values(x)
        prem = all(bool(lim.holds(torch.tensor(v[lim.fn]))) for lim in self.premise)
        conc = all(bool(lim.holds(torch.tensor(v[lim.fn]))) for lim in self.conclusion)
        return prem and not conc and all(math.isfinite(v[k]) for k in v)

    def used(self):
        """The names of the functions the premise and the conclusion read."""
        return sorted({lim.fn for lim in self.premise + self.conclusion})


@dataclass
class Stats:
    """Where the time went and how many boxes were handled."""

    boxes: int = 0
    batches: int = 0
    bound_s: float = 0.0
    search_s: float = 0.0
    split_s: float = 0.0
    total_s: float = 0.0

    def as_dict(self):
        return dict(self.__dict__)


@dataclass
class Result:
    status: str
    condition: str
    leaves: int = 0
    min_margin: float = math.inf
    counterexample: list | None = None
    values: dict | None = None
    open_boxes: int = 0
    reason: str = ""
    stats: Stats = field(default_factory=Stats)
    leaf_boxes: tuple | None = None  # (lo, hi, kind) arrays; kind 0 premise impossible, 1 conclusion holds
    pieces: list | None = None  # on a cluster: per piece of the root box, its work (`safedoa.search.distributed`)

    def summary(self) -> dict:
        out = {"status": self.status, "condition": self.condition, "leaves": self.leaves,
               "min_margin": self.min_margin if math.isfinite(self.min_margin) else None,
               "counterexample": self.counterexample, "values": self.values,
               "open_boxes": self.open_boxes, "time_s": self.stats.total_s, "stats": self.stats.as_dict()}
        if self.reason:
            out["reason"] = self.reason
        return out


@dataclass(frozen=True)
class Budget:
    """Limits of one search: boxes processed, wall time, boxes bounded per batch (a level
    search must bound every box whose level is below the optimum anyway, so large batches
    cost little extra and save queue work), how many open boxes per batch gradient ascent
    starts from (0: sampling only), the torch device of the boxes ("cuda" where present;
    counterexamples are re-checked on the CPU in plain float64 either way), and the Dask
    cluster the search is split over (an object with `verify` and `level_search` methods such
    as `safedoa.search.cluster.Cluster`; none: in this process;
    the box limit then bounds each piece of the root box).

    The box count is what bounds a search by default, so that a result is the same on a busy
    machine as on an idle one; `time_s` (none by default) is a user's safety net, and a
    search it stops says so ("time budget spent"). The stall rule, also a count: a level
    search stops once its certified lower bound has risen by at most `stall_tol` times
    max(|upper|, |lower|) over the last `stall` boxes it bounded (0: no such rule), and says
    so. `for_dimension` and `for_quadratic` give the defaults of a system's dimension."""

    time_s: float = math.inf
    boxes: int = BOXES
    stall: int = 0
    stall_tol: float = 1e-3
    batch: int = 65536
    ascent: int = 256  # boxes per batch from whose centre gradient ascent looks for a counterexample
    device: str = "cpu"  # where boxes are bounded: "cpu" or "cuda"
    cluster: object = field(default=None, compare=False)  # a safedoa.search.cluster.Cluster, or None

    def __post_init__(self):
        if not (self.boxes >= 1 and self.stall >= 0 and self.stall_tol >= 0 and self.time_s >= 0 and self.batch >= 1):
            raise ValueError(f"a search budget needs boxes >= 1, stall >= 0, stall_tol >= 0, time_s >= 0 and "
                             f"batch >= 1, got boxes={self.boxes}, stall={self.stall}, stall_tol={self.stall_tol}, "
                             f"time_s={self.time_s}, batch={self.batch}")

    @classmethod
    def for_dimension(cls, n: int, **changes) -> "Budget":
        """The default budget of a level search in n dimensions (`DEFAULT_BOXES`, `DEFAULT_STALL`),
        with `changes`."""
        return cls(**{"boxes": by_dimension(DEFAULT_BOXES, n, BOXES), "stall": by_dimension(DEFAULT_STALL, n, 0),
                      **changes})

    @classmethod
    def for_quadratic(cls, n: int, **changes) -> "Budget":
        """The default budget of the quadratic certificate's level search in n dimensions
        (`QUAD_BOXES`, no stall rule), with `changes`."""
        return cls(**{"boxes": by_dimension(QUAD_BOXES, n, BOXES), **changes})

    def rule(self) -> str:
        """The budget in words, as a search's summary and the command line print it."""
        out = f"at most {self.boxes} boxes"
        if self.stall:
            out += (f", or until the certified lower bound rises by at most {self.stall_tol:g} (relative) over "
                    f"{self.stall} boxes")
        if math.isfinite(self.time_s):
            out += f", or {self.time_s:g} s (a safety net)"
        return out




def _bounds(cond: Condition, lo, hi, names=None):
    """name -> (L, U, widths or None) for every function the condition uses."""
    out = {}
    for name in names or cond.used():
        fn = cond.functions[name]
        if hasattr(fn, "bounds_and_widths"):
            out[name] = fn.bounds_and_widths(lo, hi)
        else:
            out[name] = (*fn.bounds(lo, hi), None)
    return out


class _TightPolicy:
    """When to pay for tight bounds: always for the first batches, then only while they
    decide at least `min_share` of the boxes they are tried on (and on every `retry`-th
    batch, in case that changes as boxes shrink). Performance only: every bound is sound."""

    def __init__(self, min_share: float = 0.05, retry: int = 8):
        self.min_share, self.retry = min_share, retry
        self.calls = self.tried = self.decided = 0

    def use(self) -> bool:
        self.calls += 1
        return self.tried < 2 * 4096 or self.decided >= self.min_share * self.tried or self.calls % self.retry == 0

    def record(self, tried: int, decided: int):
        self.tried += tried
        self.decided += decided


def _assess(cond: Condition, lo, hi, scale, policy: _TightPolicy | None = None, key: tuple | None = None):
    """Bounds and classification of a batch of boxes, in two stages: cheap bounds for all,
    then, on the boxes they leave undecided, the tight bounds of the functions that have
    them (`has_tight`, e.g. CROWN for networks), intersected with the cheap ones, as long
    as `policy` finds them worth their cost. A box is decided when its premise is impossible
    or its conclusion holds.

    A level search passes `key` = (fn, level). It orders its boxes by their lower bound of
    fn, and the smallest one is its certified level, so fn's tight bound is taken on every
    undecided box whatever the policy; and a box whose lower bound of fn reaches the level
    counts as decided (the search prunes it). Without this, the policy stopped CROWN on a 3-D
    network once fewer than 5% of the boxes it tried closed, and interval keys of -3 held the
    certified level there while the counterexamples lay at 0.73 (1.5 million boxes)."""

    def decided(B, verdict):
        done = verdict[0] | verdict[1]
        return done | (B[key[0]][0] >= key[1]) if key is not None else done

    B = _bounds(cond, lo, hi)
    verdict = _classify(cond, B, lo, hi, scale, key)
    undecided = ~decided(B, verdict)
    tight = [n for n in B if getattr(cond.functions[n], "has_tight", False)] if undecided.any() else []
    use = bool(tight) and (policy is None or policy.use())
    names = tight if use else [n for n in tight if key is not None and n == key[0]]
    if names:
        idx = undecided.nonzero()[:, 0]
        for n in names:
            L, U, w = B[n]
            tL, tU, tw = cond.functions[n].bounds_and_widths(lo[idx], hi[idx], tight=True)
            L, U, w = L.clone(), U.clone(), w.clone()
            L[idx], U[idx], w[idx] = torch.maximum(L[idx], tL), torch.minimum(U[idx], tU), tw
            B[n] = (L, U, w)
        verdict = _classify(cond, B, lo, hi, scale, key)
        if use and policy is not None:
            policy.record(int(undecided.sum()), int((undecided & decided(B, verdict)).sum()))
    return B, *verdict


def _classify(cond: Condition, B, lo, hi, scale, key: tuple | None = None):
    """For a batch of boxes: (premise impossible, conclusion holds, margin, split dimension).

    The split dimension is the one that adds most width to the enclosures of the limits
    still undecided on the box (each normalised by its enclosure's width), with the
    relative side length as a tie-breaker. A level search's `key` = (fn, level) counts as
    such a limit, fn <= level, so that its boxes are also split where their lower bound of
    fn is loose (without it, a 3-D search split only the coordinate that moved f(x) out of
    X until its boxes were flat, their lower bound of W_N stuck at 0.56 where W_N was 0.98
    and the counterexamples lay at 0.73).
    """
    n_boxes = lo.shape[0]
    impossible = torch.zeros(n_boxes, dtype=torch.bool, device=lo.device)
    score = 1e-3 * (hi - lo) / scale
    for lim in cond.premise:
        L, U, w = B[lim.fn]
        imp = lim.impossible_on(L, U)
        impossible |= imp
        score += _spread(w, L, U, ~imp & ~lim.holds_on(L, U))
    if key is not None:
        L, U, w = B[key[0]]
        score += _spread(w, L, U, ~impossible & (L <= key[1]) & (U > key[1]))
    holds = torch.ones_like(impossible)
    margin = torch.full((n_boxes,), math.inf, dtype=torch.float64, device=lo.device)
    for lim in cond.conclusion:
        L, U, w = B[lim.fn]
        ok = lim.holds_on(L, U)
        holds &= ok
        margin = torch.minimum(margin, lim.slack(L, U))
        score += _spread(w, L, U, ~ok)
    return impossible, holds & ~impossible, margin, torch.argmax(score, dim=1)


def _spread(w, L, U, undecided):
    """Each coordinate's share of an enclosure's width [L, U] (w: the width it adds, or None),
    on the boxes where its limit is undecided."""
    if w is None:
        return 0.0
    return torch.nan_to_num(w / (U - L).clamp(min=1e-300)[:, None]) * undecided[:, None]


def _violating(cond: Condition, x):
    """Mask of points where the premise holds and the conclusion fails (batched)."""
    v = {name: cond.functions[name](x) for name in cond.used()}
    prem = torch.ones(x.shape[0], dtype=torch.bool, device=x.device)
    for lim in cond.premise:
        prem &= lim.holds(v[lim.fn])
    conc = torch.ones_like(prem)
    for lim in cond.conclusion:
        conc &= lim.holds(v[lim.fn])
    finite = torch.stack([torch.isfinite(t) for t in v.values()]).all(0)
    return prem & ~conc & finite, v


def ascend(cond: Condition, x, lo, hi, steps: int = 8):
    """Projected sign-gradient ascent on the violation min(premise slack, conclusion excess)
    from the points x, each kept inside its box [lo, hi]; returns the final points.

    A point with both terms positive is a counterexample candidate (re-checked by plain
    evaluation before it is used): this finds counterexamples in boxes whose centre and
    random point miss them, so that falsification and the upper bound of a level search
    come earlier."""
    x = x.clone()
    width = hi - lo
    for k in range(steps):
        x.requires_grad_(True)
        v = {name: cond.functions[name](x) for name in cond.used()}
        slack = [lim.slack(v[lim.fn], v[lim.fn]) for lim in cond.premise]
        obj = -torch.stack([lim.slack(v[lim.fn], v[lim.fn]) for lim in cond.conclusion]).min(0).values
        if slack:
            obj = torch.minimum(obj, torch.stack(slack).min(0).values)
        (g,) = torch.autograd.grad(torch.nan_to_num(obj).sum(), x)
        with torch.no_grad():
            x = torch.minimum(torch.maximum(x + 0.25 * 0.7**k * width * torch.sign(g), lo), hi)
    return x.detach()


def _search(cond: Condition, lo, hi, gen, ascent: int):
    """Candidate points of the open boxes: centre and a random point of every box and, if
    none of them violates the condition, gradient ascent from the centres of the first
    `ascent` boxes. Returns (points, mask of violating points (batched evaluation), values)."""
    pts = _candidates(lo, hi, gen)
    bad, v = _violating(cond, pts)
    if ascent and not bad.any():
        k = min(ascent, lo.shape[0])
        pts = torch.cat([pts, ascend(cond, pts[:k], lo[:k], hi[:k])])
        bad, v = _violating(cond, pts)
    return pts, bad, v


def _split(lo, hi, d):
    rows = torch.arange(lo.shape[0], device=lo.device)
    mid = (lo[rows, d] + hi[rows, d]) / 2
    hi_left, lo_right = hi.clone(), lo.clone()
    hi_left[rows, d] = mid
    lo_right[rows, d] = mid
    return torch.cat([lo, lo_right]), torch.cat([hi_left, hi])


def _candidates(lo, hi, gen):
    centre = (lo + hi) / 2
    rand = lo + (hi - lo) * torch.rand(lo.shape, generator=gen, dtype=lo.dtype)
    return torch.cat([centre, rand])


def _root(cond: Condition, device: str = "cpu"):
    """The root box as a batch of one on `device`, and the side lengths used to compare widths."""
    if device == "cuda" and not torch.cuda.is_available():
        raise VerificationError("device 'cuda' asked for, but torch sees no CUDA device")
    lo = torch.as_tensor(cond.lo, dtype=torch.float64, device=device)[None]
    hi = torch.as_tensor(cond.hi, dtype=torch.float64, device=device)[None]
    return lo, hi, (hi - lo).clamp(min=1e-300)


class _Leaves:
    """Closed boxes: kind 0 (premise impossible) or 1 (conclusion holds)."""

    def __init__(self, keep: bool):
        self.keep, self.count, self.lo, self.hi, self.kind = keep, 0, [], [], []

    def add(self, lo, hi, kind):
        self.count += lo.shape[0]
        if self.keep and lo.shape[0]:
            self.lo.append(lo)
            self.hi.append(hi)
            self.kind.append(kind.to(torch.int8) if torch.is_tensor(kind)
                             else torch.full((lo.shape[0],), kind, dtype=torch.int8, device=lo.device))

    def arrays(self):
        if not (self.keep and self.lo):
            return None
        return tuple(torch.cat(t).cpu().numpy() for t in (self.lo, self.hi, self.kind))


def _confirm(cond, pts, limit: int = 64):
    """First of the first `limit` points that the plain float64 re-check confirms, or None."""
    for p in pts[:limit].tolist():
        if cond.violates(p):
            return p
    return None


def verify(cond: Condition, budget: Budget = Budget(), progress: bool = False,
           record_leaves: bool = True, seed: int = 0) -> Result:
    """Branch and bound on one condition: `verified`, `falsified` (with a re-checked
    counterexample) or `unknown` (budget spent, with the number of boxes left open).
    With `budget.cluster`, pieces of the root box are verified on the cluster's Dask
    workers (`safedoa.search.distributed`)."""
    if budget.cluster is not None:
        return budget.cluster.verify(cond, budget=budget, progress=progress, record_leaves=record_leaves, seed=seed)
    t0 = time.perf_counter()
    stats = Stats()
    lo, hi, scale = _root(cond, budget.device)
    gen = torch.Generator(device=lo.device).manual_seed(seed)
    policy = _TightPolicy()
    queue_lo, queue_hi = [lo], [hi]
    leaves = _Leaves(record_leaves)
    min_margin = math.inf
    bar = tqdm(desc=cond.name, unit="box", disable=not progress)
    try:
        while queue_lo:
            lo, hi = torch.cat(queue_lo), torch.cat(queue_hi)
            queue_lo, queue_hi = [], []
            if lo.shape[0] > budget.batch:  # process a batch, keep the rest (depth first)
                queue_lo, queue_hi = [lo[budget.batch:]], [hi[budget.batch:]]
                lo, hi = lo[:budget.batch], hi[:budget.batch]
            elapsed = time.perf_counter() - t0
            if elapsed > budget.time_s or stats.boxes >= budget.boxes:
                open_n = lo.shape[0] + sum(q.shape[0] for q in queue_lo)
                reason = "time budget spent" if elapsed > budget.time_s else "box budget spent"
                stats.total_s = time.perf_counter() - t0
                return Result(UNKNOWN, cond.name, leaves.count, min_margin, open_boxes=open_n,
                              reason=reason, stats=stats)
            stats.boxes += lo.shape[0]
            stats.batches += 1
            t = time.perf_counter()
            _, impossible, holds, margin, dim = _assess(cond, lo, hi, scale, policy)
            stats.bound_s += time.perf_counter() - t
            closed = impossible | holds
            if holds.any():
                min_margin = min(min_margin, float(margin[holds].min()))
            leaves.add(lo[closed], hi[closed], holds[closed])
            lo, hi, dim = lo[~closed], hi[~closed], dim[~closed]
            bar.update(int(closed.sum()))
            if lo.shape[0] == 0:
                continue
            t = time.perf_counter()
            pts, bad, _ = _search(cond, lo, hi, gen, budget.ascent)
            stats.search_s += time.perf_counter() - t
            if bad.any():
                p = _confirm(cond, pts[bad])
                if p is not None:
                    stats.total_s = time.perf_counter() - t0
                    return Result(FALSIFIED, cond.name, leaves.count, min_margin, counterexample=p,
                                  values=cond.point_values(p), stats=stats)
            t = time.perf_counter()
            slo, shi = _split(lo, hi, dim)
            queue_lo.insert(0, slo)
            queue_hi.insert(0, shi)
            stats.split_s += time.perf_counter() - t
    finally:
        bar.close()
    stats.total_s = time.perf_counter() - t0
    return Result(VERIFIED, cond.name, leaves.count, min_margin, stats=stats, leaf_boxes=leaves.arrays())


@dataclass
class LevelResult:
    """Largest level c with: premise and level_fn <= c => conclusion.

    lower: certified (every point where the premise holds and the conclusion fails has
    level_fn > lower). upper: level_fn at a re-checked counterexample (or the cap when the
    condition held on the whole premise up to it). gap = upper - lower. leaf_boxes, when
    recorded, cover the root box and prove the condition at level `lower`: kind 0 boxes
    make the premise (with level_fn <= lower) impossible, kind 1 boxes satisfy the conclusion.
    """

    fn: str
    lower: float
    upper: float
    counterexample: list | None
    capped: bool
    stats: Stats
    iterations: int = 0
    verifications: int = 0
    leaves: int = 0
    min_margin: float = math.inf
    leaf_boxes: tuple | None = None
    budget_spent: bool = False  # stopped by its budget (boxes, stall rule or time), not by the tolerance
    stop: str = ""  # what stopped it, in words
    pieces: list | None = None  # on a cluster: per piece of the root box, its work (`safedoa.search.distributed`)

    @property
    def gap(self):
        return self.upper - self.lower

    def verification(self, condition: str) -> Result:
        """The verification of `condition` (the searched one with level_fn <= lower) that the
        recorded leaves are: verified, each leaf closed as a final `verify` at that level
        would close it. Without recorded leaves (a bisection, or record_leaves=False): None."""
        if self.leaf_boxes is None:
            return None
        return Result(VERIFIED, condition, self.leaves, self.min_margin, stats=self.stats, leaf_boxes=self.leaf_boxes,
                      pieces=self.pieces)

    def summary(self):
        return {"fn": self.fn, "lower": self.lower, "upper": self.upper, "gap": self.gap,
                "counterexample": self.counterexample, "capped": self.capped,
                "leaves": self.leaves, "time_s": self.stats.total_s, "boxes": self.stats.boxes,
                "verifications": self.verifications, "budget_spent": self.budget_spent,
                "stop": self.stop, "stats": self.stats.as_dict()}


def strictly_below(v: float) -> float:
    """A float strictly below v (for a strict certified level)."""
    return v - (abs(v) * 1e-12 + 1e-300)


def level_search(cond: Condition, fn: str, cap: float, rel_tol: float = 1e-3,
                 budget: Budget = Budget(), progress: bool = False, seed: int = 0,
                 record_leaves: bool = True, abs_tol: float = 0.0, shared=None) -> LevelResult:
    """Best-first branch and bound for c* = min(cap, inf{fn(x): premise(x), conclusion fails}).

    Boxes are processed in order of their lower bound of `fn`; the smallest lower bound of
    the open boxes is a certified lower bound of c*, the best counterexample an upper one.
    Stops when (upper - lower) <= max(rel_tol * |upper|, abs_tol), when no box is left, or
    at the budget.

    With `budget.cluster` the root box is cut into pieces searched on the cluster's Dask
    workers (`safedoa.search.distributed`). `shared` (used there) is an upper bound found elsewhere,
    with `get()` and `offer(value, point)`: boxes whose lower bound reaches it are pruned too
    (sound: every failing point in them has fn >= it), while `upper` and `counterexample`
    stay this search's own.
    """
    if fn not in cond.functions:
        raise VerificationError(f"{cond.name}: level function {fn!r} is unknown")
    if budget.cluster is not None:
        return budget.cluster.level_search(cond, fn, cap, budget=budget, rel_tol=rel_tol, progress=progress,
                                           seed=seed, record_leaves=record_leaves, abs_tol=abs_tol)
    t0 = time.perf_counter()
    stats = Stats()
    lo, hi, scale = _root(cond, budget.device)
    gen = torch.Generator(device=lo.device).manual_seed(seed)
    policy = _TightPolicy()
    key = torch.full((1,), -math.inf, dtype=torch.float64, device=lo.device)  # lower bound of fn per box
    upper, best, spent = float(cap), None, False
    leaves = _Leaves(record_leaves)
    record = leaves.add
    min_margin, it = math.inf, 0
    search = cond.with_premise(Limit(fn))  # so that fn is bounded with the rest
    bar = tqdm(desc=f"{cond.name}: level of {fn} (budget {budget.boxes} boxes)", unit="box",
               total=budget.boxes, disable=not progress)

    own = upper  # this search's own upper bound (backed by `best`); `upper` may be lower, shared
    stop, marks = "tolerance", []  # marks: (boxes bounded, certified lower bound) before each batch
    while lo.shape[0]:
        if shared is not None:
            upper = min(own, shared.get())
        lower = min(float(key.min()), upper)
        if upper - lower <= max(rel_tol * abs(upper), abs_tol, 1e-12):
            break
        if stats.boxes >= budget.boxes:
            spent, stop = True, f"box budget ({budget.boxes} boxes)"
            break
        if time.perf_counter() - t0 > budget.time_s:
            spent, stop = True, f"time budget spent ({budget.time_s:g} s)"
            break
        marks.append((stats.boxes, lower))
        if budget.stall and stats.boxes >= budget.stall:
            b0, before = next((b, v) for b, v in reversed(marks) if b <= stats.boxes - budget.stall)
            if lower - before <= budget.stall_tol * max(abs(upper), abs(lower), 1e-12):
                spent, stop = True, (f"stalled: the certified lower bound rose by {lower - before:.3g} over the "
                                     f"last {stats.boxes - b0} boxes (stall rule: {budget.rule()})")
                break
        it += 1
        k = min(budget.batch, lo.shape[0])
        if k < lo.shape[0]:
            order = torch.topk(key, k, largest=False).indices
            rest = torch.ones(lo.shape[0], dtype=torch.bool, device=lo.device)
            rest[order] = False
            blo, bhi = lo[order], hi[order]
            lo, hi, key = lo[rest], hi[rest], key[rest]
        else:
            blo, bhi = lo, hi
            lo, hi, key = lo[:0], hi[:0], key[:0]
        stats.boxes += blo.shape[0]
        stats.batches += 1
        bar.update(min(k, max(budget.boxes - bar.n, 0)))
        t = time.perf_counter()
        B, impossible, holds, margin, dim = _assess(search, blo, bhi, scale, policy, key=(fn, upper))
        bkey = B[fn][0]
        above = ~impossible & ~holds & (bkey >= upper)
        if holds.any():
            min_margin = min(min_margin, float(margin[holds].min()))
        record(blo[impossible | above], bhi[impossible | above], 0)
        record(blo[holds], bhi[holds], 1)
        drop = impossible | holds | above
        stats.bound_s += time.perf_counter() - t
        blo, bhi, bkey, dim = blo[~drop], bhi[~drop], bkey[~drop], dim[~drop]
        if blo.shape[0] == 0:
            continue
        t = time.perf_counter()
        pts, bad, v = _search(search, blo, bhi, gen, budget.ascent)
        if bad.any():
            p = _confirm(cond, pts[bad][torch.argsort(v[fn][bad])], limit=16)  # lowest fn first
            if p is not None and cond.functions[fn].point(p) < upper:
                upper, best = cond.functions[fn].point(p), p
                own = upper
                if shared is not None:
                    shared.offer(own, p)
        stats.search_s += time.perf_counter() - t
        t = time.perf_counter()
        keep = bkey < upper
        record(blo[~keep], bhi[~keep], 0)
        slo, shi = _split(blo[keep], bhi[keep], dim[keep])
        lo, hi = torch.cat([lo, slo]), torch.cat([hi, shi])
        key = torch.cat([key, bkey[keep].repeat(2)])
        stats.split_s += time.perf_counter() - t
        if progress:
            bar.set_postfix(lower=f"{min(float(key.min()), upper):.6g}", upper=f"{upper:.6g}",
                            open=lo.shape[0])
    bar.close()
    raw = min(float(key.min()) if key.numel() else upper, upper)
    lower = strictly_below(raw)
    record(lo, hi, 0)  # every open box has fn >= raw > lower: premise impossible at `lower`
    stats.total_s = time.perf_counter() - t0
    return LevelResult(fn, lower, own, best, capped=best is None, stats=stats, iterations=it,
                       leaves=leaves.count, min_margin=min_margin, leaf_boxes=leaves.arrays(),
                       budget_spent=spent, stop=stop if lo.shape[0] or spent else "no box left")


def bisection(cond: Condition, fn: str, lo: float, hi: float, rel_tol: float = 1e-3,
              budget: Budget = Budget(), progress: bool = False, abs_tol: float = 0.0) -> LevelResult:
    """The paper's method: bisect the level of `fn` in [lo, hi], verifying from scratch at
    every midpoint (premise + fn <= c). Returns the last verified and first failed levels."""
    t0 = time.perf_counter()
    stats = Stats()
    good, bad, cex, n = lo, hi, None, 0
    top = verify(cond.with_premise(Limit(fn, hi=hi)), budget, record_leaves=False)
    n += 1
    stats.boxes += top.stats.boxes
    if top.status == VERIFIED:
        stats.total_s = time.perf_counter() - t0
        return LevelResult(fn, hi, hi, None, capped=True, stats=stats, verifications=n)
    cex = top.counterexample
    while bad - good > max(rel_tol * abs(bad), abs_tol, 1e-12):
        mid = (good + bad) / 2
        r = verify(cond.with_premise(Limit(fn, hi=mid)), budget, record_leaves=False)
        n += 1
        stats.boxes += r.stats.boxes
        if r.status == VERIFIED:
            good = mid
        else:
            bad, cex = mid, r.counterexample or cex
    stats.total_s = time.perf_counter() - t0
    return LevelResult(fn, good, bad, cex, capped=False, stats=stats, verifications=n)
