"""The evidence of grown cells (verified backward reachability), re-proved round by round:
a cell of round r >= 1 with j steps has B and [f^i](B), i < j, in S and [f^j](B) in X and in
the core or in the cells of earlier rounds. The engine's twin is `safedoa.certificates.grow`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .functions import Checker
from .leaves import CHUNK, prove
from .reach import Reach


def _edges(lo, hi, k):
    e = lo + (hi - lo) * (np.arange(k + 1, dtype=np.float64) / k)
    e[0], e[-1] = lo, hi
    return e


def _table(marks):
    """The summed-area table of a mask: S[i] = the marked cells below index i on every axis
    (one more entry per axis, the first 0), summed in place (int32: a grid has at most
    2^27 cells, `reader.MAX_FINE_CELLS`)."""
    S = np.zeros([k + 1 for k in marks.shape], np.int32)
    S[(slice(1, None),) * marks.ndim] = marks
    for d in range(S.ndim):
        np.cumsum(S, axis=d, out=S)
    return S


def _covered(S, edges, L, U):
    """Are all grid cells that meet the boxes [L, U] marked? (S: summed-area table)"""
    n = len(edges)
    i0 = np.stack([np.clip(np.searchsorted(edges[d], L[:, d], "right") - 1, 0, len(edges[d]) - 2) for d in range(n)], 1)
    i1 = np.stack([np.clip(np.searchsorted(edges[d], U[:, d], "left") - 1, 0, len(edges[d]) - 2) for d in range(n)], 1)
    total = np.zeros(len(L), np.int64)
    for corner in range(2 ** n):
        idx = tuple(np.where(corner >> d & 1, i1[:, d] + 1, i0[:, d]) for d in range(n))
        total += (-1) ** (n - bin(corner).count("1")) * S[idx]
    return total == np.prod(i1 - i0 + 1, 1)


def _reaches(reach: Reach, steps, S, edges, lo_X, hi_X, core, P, c2):
    """The test of cells with steps j (their entries of `steps`): B and [f^i](B), i < j, in S;
    [f^j](B) in X and covered by the marked cells (table S) or inside the core (its box, or
    its affine enclosure inside {V_P <= c2})."""
    def test(blo, bhi, own):
        (L, U), ok, vmax = reach.run(blo, bhi, steps[own], P)
        ok &= np.all((L >= lo_X) & (U <= hi_X) & (L <= U), 1)
        idx = ok.nonzero()[0]
        hit = _covered(S, edges, L[idx], U[idx]) | (vmax[idx] <= c2)
        rest = idx[~hit]
        if len(rest):
            hit[~hit] = core(L[rest], U[rest])
        ok[idx] = hit
        return ok
    return test


def _fine_mask(index, shape, s: int, D: int, values=True, fill=False) -> np.ndarray:
    """The cells `index` of the grid shape * 2^s as a mask of the grid shape * 2^D (or, with
    `values`, those values there and `fill` elsewhere)."""
    m = np.full(int(np.prod(shape)) << (len(shape) * s), fill, np.asarray(values).dtype)
    m[index] = values
    m = m.reshape([k << s for k in shape])
    for d in range(len(shape)):
        m = m.repeat(2 ** (D - s), axis=d)
    return m


CELLS_PER_TASK = 5 * CHUNK  # cells of a round re-proved by one task on a cluster (as LEAVES_PER_TASK)


@dataclass(frozen=True)
class GrownCells:
    """What the re-proof of the grown cells reads: the growth's grid over the box X (`lo_X`,
    `hi_X`), its cells (flat `index` on the grid shape * 2^`splits`, `rounds`, `steps`), the
    core {V_P <= c2} ∪ {x in X : W_N <= w2} (w2 None: none) ∪ {x in X : L <= level}, the
    enclosures' form (`affine`, `order`), and whether the cells hold controls (`held`: their
    enclosures on the way are in X as well as in S)."""

    shape: tuple
    lo_X: np.ndarray
    hi_X: np.ndarray
    index: np.ndarray
    rounds: np.ndarray
    steps: np.ndarray
    splits: np.ndarray
    P: np.ndarray
    c2: float
    w2: float | None
    level: float | None
    affine: bool
    order: int
    held: bool = False

    @property
    def D(self) -> int:
        return int(self.splits.max()) if len(self.splits) else 0

    def boxes(self, sel):
        """(lo, hi) of the cells `sel`."""
        n, lo, hi = len(self.shape), np.zeros((len(sel), len(self.shape))), np.zeros((len(sel), len(self.shape)))
        for t in np.unique(self.splits[sel]):
            k = self.splits[sel] == t
            sub = np.stack(np.unravel_index(self.index[sel[k]], [m << int(t) for m in self.shape]), 1)
            e = [_edges(self.lo_X[d], self.hi_X[d], self.shape[d] << int(t)) for d in range(n)]
            lo[k] = np.stack([e[d][sub[:, d]] for d in range(n)], 1)
            hi[k] = np.stack([e[d][sub[:, d] + 1] for d in range(n)], 1)
        return lo, hi

    @cached_property
    def round_of(self) -> np.ndarray:
        """The round of the cell over each cell of the finest grid (-1: none; cells do not
        overlap), worked out once for all the rounds' marks."""
        out = np.full([k << self.D for k in self.shape], -1, np.int64)
        for t in np.unique(self.splits):
            sel = self.splits == t
            out = np.maximum(out, _fine_mask(self.index[sel], self.shape, int(t), self.D, self.rounds[sel], -1))
        return out

    def marks(self, r: int) -> np.ndarray:
        """The cells of the rounds before r, as a mask of the finest grid."""
        return (self.round_of >= 0) & (self.round_of < r)


def prove_cells(checker: Checker, cells: GrownCells, r: int, sel, depth: int, budget: int, tick=None, table=None):
    """Re-prove the cells `sel`, all of round r: round 0 inside the core; round r >= 1 with
    steps j in S, so their enclosures [f^i] for i < j (held controls: in X too), and [f^j] in
    X and in the core or in the cells of rounds < r. Returns the position (in `cells`) of the
    first cell not re-proved, or None. Depends on the cells of earlier rounds only through their record, so rounds and
    parts of a round can be re-proved in any order, or at once on a cluster. `table`: the
    summed-area table of the marks of rounds < r, where the caller made it already (the
    parts of one round share it)."""
    n = len(cells.shape)

    def core(L, U):  # the boxes lie in X (the callers make sure of it)
        ok = checker.bounds("V", L, U).hi <= cells.c2
        for name, top in (("W", cells.w2), ("L", cells.level)):
            if top is not None and not ok.all():
                rest = ~ok
                ok[rest] = checker.bounds(name, L[rest], U[rest]).hi <= top
        return ok

    if r == 0:
        test = lambda blo, bhi, own: core(blo, bhi)  # noqa: E731
    else:
        fine = [_edges(cells.lo_X[d], cells.hi_X[d], cells.shape[d] << cells.D) for d in range(n)]
        reach = Reach(checker, affine=cells.affine, order=cells.order,
                      within=(cells.lo_X, cells.hi_X) if cells.held else None)
        test = _reaches(reach, cells.steps[sel], _table(cells.marks(r)) if table is None else table, fine,
                        cells.lo_X, cells.hi_X, core, cells.P, cells.c2)
    k = prove(test, *cells.boxes(sel), depth, budget, tick=tick)
    return None if k is None else int(sel[k])


CELL_ARRAYS = ("cells_index", "cells_round", "cells_steps", "cells_splits")  # their names in the leaves file (and cells_control)


def cell_arrays(growth, arrays: dict):
    """The grown cells of `growth` (a `reader.GrowthClaim`) in the leaves file's `arrays`
    (`CELL_ARRAYS`; without cells_splits none is split), as (index, rounds, steps, splits)
    int64 arrays, and None; or None and why they are not cells of the claimed growth: every
    index inside its grid, rounds >= 0, steps in 1..horizon (0 in round 0), splits in range,
    no cell twice, no two cells overlapping; with candidate controls (`growth.controls`),
    cells_control names one of them for every cell of a round >= 1 (-1 in round 0)."""
    g = growth
    shape, n = g.shape, len(g.shape)
    cols = [arrays.get(k) for k in CELL_ARRAYS]
    if any(v is None for v in cols[:3]):
        return None, "the leaves file holds no grown cells (cells_index, cells_round, cells_steps)"
    if cols[3] is None:
        cols[3] = np.zeros(len(cols[0]), np.int64)
    if any(v.ndim != 1 or v.dtype.kind not in "iu" for v in cols):
        return None, "a cell array is not a list of integers"
    index, rounds, steps, splits = (np.asarray(v, np.int64) for v in cols)
    if not (len(index) == len(rounds) == len(steps) == len(splits)) \
            or np.any(splits < 0) or np.any(splits > g.split):
        return None, "cell arrays differ in length, or a cell's splits are out of range"
    D = int(splits.max()) if len(splits) else 0
    size = np.array([math.prod(shape) << (n * int(t)) for t in splits], np.int64)
    if np.any(index < 0) or np.any(index >= size):
        return None, "a cell index is not a cell of its grid"
    if np.any(rounds < 0) or np.any(steps < 0) or np.any(steps > g.steps) or np.any((rounds == 0) != (steps == 0)):
        return None, "a cell's round or steps are out of range"
    if g.controls is not None:
        control = arrays.get("cells_control")
        if control is None or control.ndim != 1 or control.dtype.kind not in "iu" or len(control) != len(index):
            return None, "the leaves file holds no control for each cell (cells_control)"
        control = np.asarray(control, np.int64)
        if np.any((rounds == 0) != (control == -1)) or np.any(control >= len(g.controls)) or np.any(control < -1):
            return None, "a cell's control is not one of the candidates (or a core cell records one)"
    count = np.zeros([k << D for k in shape], np.int8)
    for t in np.unique(splits):
        sel = splits == t
        if len(np.unique(index[sel])) != int(sel.sum()):
            return None, "a cell is recorded twice"
        count += _fine_mask(index[sel], shape, int(t), D)
    if count.max(initial=0) > 1:
        return None, "cells overlap (a cell recorded beside one of its children)"
    return (index, rounds, steps, splits), None


def check_cells(checker, growth, arrays: dict, P, c2: float, w2: float | None = None,
                level: float | None = None, depth: int = 16, budget: int = 2048, tick=None, cluster=None) -> dict:
    """Re-validate the grown cells of `growth` (a `reader.GrowthClaim`) in `arrays` round by
    round (`prove_cells`), once they are cells of it (`cell_arrays`): the core is
    {V_P <= c2} (P, c2 of (q)), with {x in X : W_N <= w2} where the neural levels are
    verified (w2 not None) and {x in X : L <= level} with a Lyapunov core. With a `cluster`
    (`safedoa.search.cluster.Cluster`), the rounds' parts of at most `CELLS_PER_TASK` cells are
    re-proved on its workers, the same proofs. Returns {"ok": bool, "cells": count, "reason":
    ..., "obligation": the one that fails}. `tick(k)`: told as k more cells are re-proved.
    With candidate controls (`growth.controls`), `checker` is a list, one `Checker` of
    f(., u) per candidate: each cell is re-proved with its control's, held for its j steps."""
    g = growth
    cols, why = cell_arrays(g, arrays)
    out = {"ok": False, "cells": int(len(cols[0])) if cols else 0}
    if why:
        return out | {"obligation": "cells", "reason": why}
    index, rounds, steps, splits = cols
    controlled = g.controls is not None
    out["obligation"] = "controlled cells re-proved" if controlled else "cells re-proved"
    control = np.asarray(arrays["cells_control"], np.int64) if controlled else np.zeros(len(index), np.int64)
    checkers = checker if controlled else [checker]
    cells = GrownCells(g.shape, g.lo, g.hi, index, rounds, steps, splits, np.asarray(P, float), c2,
                       w2, level, g.affine, g.order, controlled)
    order = np.argsort(cells.rounds, kind="stable")
    parts = []
    for r in np.unique(cells.rounds):
        sel = order[cells.rounds[order] == r]
        sel = sel[np.argsort(cells.steps[sel], kind="stable")]  # parts of like steps: none waits on a long one
        for k in np.unique(np.maximum(control[sel], 0)):  # with controls: each candidate's cells with its checker
            own = sel[np.maximum(control[sel], 0) == k]
            step = CELLS_PER_TASK if cluster is not None else len(own)
            parts += [(int(r), int(k), own[a:a + step]) for a in range(0, len(own), step)]
    if cluster is None:
        bad = _serial(checkers, cells, parts, depth, budget, tick)
    else:
        on = cluster.scatter((checkers, cells))
        bad = cluster.map(_prove_part, [(on, r, k, sel, depth, budget) for r, k, sel in parts],
                          sizes=[len(sel) for _, _, sel in parts], tick=tick, window=2 * cluster.workers)
    i = next((k for k in bad if k is not None), None)  # the first cell not re-proved, in the order of rounds
    if i is not None:
        lo, hi = cells.boxes(np.array([i]))
        out["reason"] = (f"cell {int(index[i])} (split {int(splits[i])}, round {int(rounds[i])}, "
                         f"{int(steps[i])} steps" + (f", control {g.controls[control[i]].tolist()}" if controlled else "")
                         + f") {lo[0].tolist()} .. {hi[0].tolist()} is not re-proved")
        return out
    out["ok"] = True
    return out


def _serial(checkers, cells, parts, depth, budget, tick):
    """`prove_cells` on each part (r, control k, cells) in turn, the marks' table made once a
    round."""
    made = None, None
    for r, k, sel in parts:
        if made[0] != r:
            made = r, (_table(cells.marks(r)) if r else None)
        yield prove_cells(checkers[k], cells, r, sel, depth, budget, tick, made[1])


def _prove_part(on, r, k, sel, depth, budget):
    checkers, cells = on
    with np.errstate(over="ignore", invalid="ignore"):  # as `check_certificate`, on a worker
        return prove_cells(checkers[k], cells, r, sel, depth, budget)


