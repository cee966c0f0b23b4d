"""Verified backward reachability: a certified safe ROA grown over a grid of cells (ours,
beyond the paper; the book's chapter 18, "Verified backward reachability").

If R is a safe ROA and, for every x in a box B, x, f(x), ..., f^(j-1)(x) are in S and f^j(x)
is in R, then every point of B is in the safe DOA: its trajectory is safe for j steps and
then in R. Starting from the certified core R0 = {x in X : W_N(x) <= w2} ∪ {V_P(x) <= c2},
a cell B of a uniform grid over X joins in round r when, for some 1 <= j <= m (`steps`),

    B ⊂ S,   [f^i](B) ⊂ S for 1 <= i < j,   [f^j](B) ⊂ X,

and [f^j](B) lies in R0 (by a bound of V_P or W_N on the enclosure) or in the cells of
R0 and of rounds before r. By induction on the round, R0 and all added cells form a safe
ROA. Rounds repeat to a fixed point (or `rounds`).

Enclosures [f^j](B) come from `reach.Reach`: outward rounded, the intersection of two box
forms (the step-wise natural extension with a one-step mean-value form, and the mean-value
form of f^j on B) and an affine form (a first-order Taylor model, its remainder in Lohner's
QR frame). The affine form is also tested against {V_P <= c2} itself (V_P is convex: its
maximum over the affine set is at a vertex of its cube), which is much tighter than its box
hull once the dynamics have turned the cell. A cell stops stepping at the first j that
reaches the core, once it leaves S, or once its enclosure is wider than `width_cap` times the
side of X; `screen` bounds only the cells whose centre reaches the core in simulation (no
other cell can join: its centre would have to be in the safe DOA).

Coverage of an enclosure by marked cells is one summed-area table lookup (2^n terms) over
the grid. Each cell records its round and j, so that `safedoa check` re-validates the cells
one by one with its own interval arithmetic.
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from ..base.defaults import CELLS, SPLIT, by_dimension
from ..enclosures.bounds import SymbolicFunction
from ..enclosures.reach import Reach
from ..problem.systems import System

V_MARGIN = 1e-9  # an affine enclosure joins {V_P <= c2} at V_P <= c2 (1 - V_MARGIN): room for the checker's rounding


@dataclass(frozen=True)
class Growth:
    """Settings of the growth: `cells` grid cells in all (split over the axes in proportion
    to the sides of X; default `CELLS` by dimension), or `shape` cells per axis; `steps` m, the most steps a cell may take
    to reach the region (default: `default_steps`, from the system's time step); at most
    `rounds` rounds; `batch` cells bounded at a time; `pad`, the
    explicit margin: every enclosure is widened by pad times the side of X before it is
    tested, so that an independent checker whose rounding differs by ulps (an enclosure
    ending exactly on a cell's face, say) still finds it inside the same cells.
    `affine`: carry the affine enclosure (`reach`) beside the box forms, a Taylor model of
    `order` 1 or 2 (2: its terms quadratic in the cell's own symbols are carried from step to
    step, `safedoa.enclosures.taylor2`); `width_cap`: a cell
    stops stepping once its enclosure is wider than width_cap times the side of X along an
    axis; `screen`: only cells whose centre reaches the core in at most min(screen,
    rounds * steps) simulated steps, safely, never more than `steps` steps in a row outside
    X, are bounded (0: every cell; see `_screen`). `split`: after the fixed point on the
    grid, the cells on the region's border that did not join are split in 2^n children, which
    are bounded and grown in rounds of their own, up to `split` times (SIVIA-style: the
    boundary layer of the safe DOA gets fine cells, the interior stays coarse; each split
    multiplies the cells of the coverage table by 2^n; default: `default_split`)."""

    cells: int | None = None
    steps: int | None = None
    rounds: int = 200
    batch: int = 32768
    shape: tuple | None = None
    pad: float = 1e-12  # enclosures widened by pad * (side of X): a margin over the rounding of other checkers
    affine: bool = True
    order: int = 1
    width_cap: float = 0.5
    screen: int = 5000
    split: int | None = None

    def grid(self, system: System) -> tuple:
        if self.shape is not None:
            if len(self.shape) != system.n or min(self.shape) < 1:
                raise ValueError(f"growth: shape needs {system.n} positive cell counts, got {self.shape}")
            return tuple(int(k) for k in self.shape)
        cells = self.cells if self.cells is not None else by_dimension(CELLS, system.n)
        side = system.hi - system.lo
        h = (float(np.prod(side)) / cells) ** (1 / system.n)
        return tuple(max(1, int(round(s / h))) for s in side)

    def __post_init__(self):
        if self.cells is not None and self.cells < 1:
            raise ValueError(f"growth: cells must be positive, got {self.cells}")
        if (self.steps is not None and self.steps < 1) or self.rounds < 0 or self.batch < 1 \
                or self.screen < 0 or not self.width_cap > 0 or not (self.split is None or 0 <= self.split <= 6) \
                or self.order not in (1, 2):
            raise ValueError(f"growth: steps >= 1, rounds >= 0, batch >= 1, screen >= 0, width_cap > 0, "
                             f"0 <= split <= 6 and order 1 or 2 "
                             f"needed, got {self}")

    @classmethod
    def recorded(cls, summary: dict, **changes) -> "Growth":
        """The settings a certificate's growth ran with (its "growth" summary), with
        `changes` (for example another `shape`)."""
        kept = {k: summary[k] for k in ("steps", "pad", "affine", "order", "width_cap", "screen") if k in summary}
        return cls(**{"shape": tuple(summary["shape"]), "split": summary.get("split", 0), **kept, **changes})

    def resolved(self, system: System) -> "Growth":
        """These settings with `steps` and `split` set (`default_steps` and `default_split`
        where they are None), checked against the system (its grid)."""
        self.grid(system)
        cells = self.cells if self.cells is not None or self.shape is not None else by_dimension(CELLS, system.n)
        return dataclasses.replace(self, cells=cells, steps=default_steps(system) if self.steps is None else self.steps,
                                   split=default_split(system) if self.split is None else self.split)


def default_steps(system: System, time: float = 1.2, least: int = 8) -> int:
    """m = max(8, ceil(1.2 / dt)): the steps of a cell cover 1.2 time units of a sampled
    flow, so that a finely sampled system (dt = 0.02: m = 60) reaches as far per round as the
    paper's (dt = 0.1 and 0.05: m = 12 and 24); 8 for a map without dt. Near the boundary of
    the DOA trajectories are slow, and a cell there must reach already marked cells within m
    steps. Measured on the quick networks: tests/user_systems.py:slow (dt = 0.02, 400000
    cells) m = 8, 24, 40, 48, 60 certify 88.0%, 95.9%, 97.0%, 97.3%, 97.6% of its safe DOA
    (60 in fewer rounds than 40, and less time); Van der Pol and two-machine (200000 cells)
    m = 8: 93.6% and 96.5%, m = 12: 95.1% and 97.6%, in 1.5 and 1.2 times the time.

    In 3 dimensions and more, cells are coarse beside the core, and a cell must travel until
    the dynamics have shrunk it, so m is at least 2 tau, tau = 1 / (1 - rho(A)) the time
    constant of the linearisation in steps (power_4d: rho(A) = 0.9912, m = 229; cells stop
    earlier when they land, leave S or their enclosure grows past the cap). In 2-D longer
    horizons add little (Van der Pol, 200000 cells: m = 22 adds 1.4% of cells to m = 12 in
    1.5 times the time), and the rounds carry the cells there.

    With inputs (`grow_region`'s controls, a cell holds its constant control for j <= m
    steps): 1 in 2 dimensions, so that the feedback is memoryless, and max(8, ceil(1.2 / dt))
    beyond, a hold recorded per cell. A one-step cell must leave its own neighbourhood in one
    step, which a finely sampled system does only on a fine grid: measured on the book's
    chapter 11 3-D examples (200000 cells, split 1), m = 1 certifies 1.1% (triple integrator)
    and 3.9% (pendulum_actuator) of the reference estimate, m = 12 98.8% and 90.2%."""
    m = least if not system.dt else max(least, math.ceil(time / system.dt - 1e-9))
    if system.inputs:
        return 1 if system.n <= 2 else m
    if system.n >= 3:
        m = max(m, math.ceil(2 / (1 - system.nominal().spectral_radius)))
    return m


def default_split(system: System) -> int:
    """`SPLIT` by dimension: 2 in up to 3 dimensions, 1 above (a split cell has 2^n children,
    each bounded again; in 4-D a child stops stepping once it lands in the region of the
    coarse grid, and only children whose centre reaches the core are bounded (`_screen`)).
    Measured (quick networks, Monte Carlo over 100000 points): Van der Pol, 400000 cells,
    split 0, 1, 2: 96.5%, 97.8%, 98.6% of the safe DOA, growth 11, 11, 16 s;
    tests/user_systems.py:flow3, 100000 cells, split 0, 1, 2: 92.1%, 93.6%, 97.3%; power_4d
    from its quadratic core, 20^4 cells, split 0, 1: 55%, 81.7% (growth 66 s, 357 s). The cells
    that do not join lie in a layer one cell wide along the DOA's boundary, where
    trajectories are slow and a cell that straddles the boundary can never join; each split
    halves that layer."""
    return by_dimension(SPLIT, system.n)


@dataclass
class Core:
    """The certified safe ROA the cells grow from: {V_P <= c2} ∪ {x in X : W_N <= w2}
    ∪ {x in X : L(x) <= level} (no network, or w2 = -inf; no Lyapunov candidate L, or
    level = -inf: the quadratic ROA alone)."""

    P: np.ndarray
    c2: float
    mlp: object = None
    w2: float = -math.inf
    lyapunov: object = None  # a sympy expression L, certified at `level` (`safedoa.certificates.lyapunov`)
    level: float = -math.inf


def grid_edges(lo: float, hi: float, k: int) -> np.ndarray:
    """Cell edges along one axis: lo + (hi - lo) i / k, i = 0..k, the last exactly hi."""
    e = lo + (hi - lo) * (np.arange(k + 1, dtype=np.float64) / k)
    e[0], e[-1] = lo, hi
    return e


def refine(mask, k: int = 1):
    """A mask of grid cells (numpy or torch, one axis per state) on the grid split k times:
    each cell becomes its 2^(n k) children."""
    for d in range(mask.ndim):
        mask = mask.repeat(2**k, axis=d) if isinstance(mask, np.ndarray) else mask.repeat_interleave(2**k, dim=d)
    return mask


@dataclass
class Cells:
    """Cells over the box [lo, hi] that belong to the certified region: a cell split s times
    (`splits`) is a cell of the grid shape * 2^s (its parent's 2^n children tile the parent),
    given by its flat index on that grid (C order), the round it joined in (0: inside the core)
    and its steps j."""

    lo: np.ndarray
    hi: np.ndarray
    shape: tuple
    index: np.ndarray
    round: np.ndarray
    steps: np.ndarray
    splits: np.ndarray | None = None
    control: np.ndarray | None = None  # with inputs: each cell's control, an index into the candidates (-1: the core's)

    def __post_init__(self):
        if self.splits is None:
            self.splits = np.zeros(len(self.index), np.int8)

    @property
    def finest(self) -> int:
        """The most splits of a recorded cell (0: the grid's own cells only)."""
        return int(self.splits.max()) if len(self.splits) else 0

    def shape_at(self, s: int = 0) -> tuple:
        return tuple(k << s for k in self.shape)

    def edges(self, s: int = 0) -> list:
        return [grid_edges(a, b, k) for a, b, k in zip(self.lo, self.hi, self.shape_at(s))]

    def boxes(self, which=None) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the recorded cells (`which`: positions among them or a mask; default all)."""
        which = slice(None) if which is None else np.asarray(which)
        index, splits = self.index[which], self.splits[which]
        lo, hi = np.empty((len(index), len(self.shape))), np.empty((len(index), len(self.shape)))
        for s in np.unique(splits):
            sel, e = splits == s, self.edges(int(s))
            sub = np.unravel_index(index[sel], self.shape_at(int(s)))
            lo[sel] = np.stack([e[d][sub[d]] for d in range(len(e))], 1)
            hi[sel] = np.stack([e[d][sub[d] + 1] for d in range(len(e))], 1)
        return lo, hi

    def mask(self, s: int | None = None) -> np.ndarray:
        """The recorded cells as a mask of the grid split s times (default: `finest`)."""
        s = self.finest if s is None else s
        out = np.zeros(self.shape_at(s), bool)
        for t in np.unique(self.splits):
            m = np.zeros(int(np.prod(self.shape_at(int(t)))), bool)
            m[self.index[self.splits == t]] = True
            out |= refine(m.reshape(self.shape_at(int(t))), s - int(t))
        return out

    def contains(self, x: np.ndarray) -> np.ndarray:
        """For points x (batch, n): does a recorded cell (a closed box) contain the point?"""
        x = np.asarray(x, dtype=np.float64)
        inside = np.all((x >= self.lo) & (x <= self.hi), 1)
        m, e, out = self.mask(), self.edges(self.finest), np.zeros(len(x), bool)
        for side in ("right", "left"):  # a point on a shared face: either cell
            sub = tuple(np.clip(np.searchsorted(e[d], x[:, d], side=side) - 1, 0, m.shape[d] - 1)
                        for d in range(len(e)))
            out |= m[sub]
        return out & inside

    def grown(self) -> int:
        return int((self.round > 0).sum())

    def volume(self, which="grown") -> float:
        cell = float(np.prod((self.hi - self.lo) / np.array(self.shape)))
        sel = self.round > 0 if which == "grown" else slice(None)
        return float(np.sum(cell * 2.0 ** (-len(self.shape) * self.splits[sel].astype(np.float64))))

    def arrays(self) -> tuple:
        base = (self.index, self.round, self.steps, self.splits)
        return base if self.control is None else (*base, self.control)


@dataclass
class GrownRegion:
    """The result of `grow_region`: the cells, the rounds run and where the time went."""

    cells: Cells
    settings: Growth
    rounds: int
    per_round: list
    fixed_point: bool
    times: dict = field(default_factory=dict)
    stop: str = ""
    screened: int = 0  # cells never bounded: their centre does not reach the core in simulation
    controls: np.ndarray | None = None  # with inputs: the candidate controls u (K, m), by index

    def arrays(self) -> tuple:
        return self.cells.arrays()

    def summary(self) -> dict:
        c = self.cells
        return {"shape": list(c.shape), "lo": c.lo.tolist(), "hi": c.hi.tolist(), "steps": self.settings.steps,
                "pad": self.settings.pad, "affine": self.settings.affine, "order": self.settings.order, "width_cap": self.settings.width_cap,
                "screen": self.settings.screen, "split": self.settings.split,
                "cells_per_split": np.bincount(c.splits, minlength=self.settings.split + 1).tolist(),
                "core_cells": int((c.round == 0).sum()), "grown_cells": c.grown(),
                "grown_volume": c.volume("grown"), "rounds": self.rounds, "added_per_round": self.per_round,
                "fixed_point": self.fixed_point, "stop": self.stop, "screened_out": self.screened,
                "times": self.times} | ({} if self.controls is None else {"controls": self.controls.tolist()})


# ---- the grid: coverage by a summed-area table --------------------------------------------------

class _Grid:
    def __init__(self, system: System, shape):
        self.shape, self.n = tuple(shape), system.n
        self.lo, self.hi = system.lo, system.hi
        self.edges = [torch.from_numpy(grid_edges(a, b, k)) for a, b, k in zip(self.lo, self.hi, self.shape)]
        self.size = int(np.prod(self.shape))
        self.tlo, self.thi = torch.from_numpy(self.lo), torch.from_numpy(self.hi)
        # flat-index strides of the grid's cells and of its summed-area table (one more per axis)
        self.cell = torch.tensor([int(np.prod(self.shape[d + 1:])) for d in range(self.n)])
        self.strides = torch.tensor([int(np.prod([k + 1 for k in self.shape[d + 1:]])) for d in range(self.n)])

    def boxes(self, flat: torch.Tensor):
        sub = torch.from_numpy(np.stack(np.unravel_index(flat.numpy(), self.shape), 1))
        lo = torch.stack([self.edges[d][sub[:, d]] for d in range(self.n)], 1)
        hi = torch.stack([self.edges[d][sub[:, d] + 1] for d in range(self.n)], 1)
        return lo, hi

    def ranges(self, L, U):
        """Index ranges [i0, i1] (inclusive, per axis) of the cells that meet the boxes
        [L, U], and whether each box lies in X (NaN: no)."""
        inX = ((L >= self.tlo) & (U <= self.thi) & (L <= U)).all(1)
        i0, i1 = [], []
        for d in range(self.n):
            e, k = self.edges[d], self.shape[d]
            i0.append((torch.searchsorted(e, L[:, d].contiguous(), right=True) - 1).clamp(0, k - 1))
            i1.append((torch.searchsorted(e, U[:, d].contiguous(), right=False) - 1).clamp(0, k - 1))
        return torch.stack(i0, 1).to(torch.int32), torch.stack(i1, 1).to(torch.int32), inX

    def table(self, marks: torch.Tensor) -> tuple:
        """The marks (flat) and their summed-area table: S[k] = number of marked cells with
        index < k in every axis."""
        S = marks.reshape(self.shape).to(torch.int64)
        for d in range(self.n):
            S = torch.nn.functional.pad(S.cumsum(d), [0, 0] * (self.n - 1 - d) + [1, 0])
        return marks.reshape(-1).clone(), S.reshape(-1)

    def covered(self, table: tuple, i0, i1) -> torch.Tensor:
        """Are all cells of the ranges marked (`table`: from `table`)? Only the ranges whose
        two corner cells are marked are summed, 2^n corners of S each (the answer is the
        same: a range with an unmarked corner cell is not covered)."""
        marks, S = table
        i0, i1 = i0.long(), i1.long()
        out = marks[(i0 * self.cell).sum(1)] & marks[(i1 * self.cell).sum(1)]
        k = out.nonzero()[:, 0]
        if k.numel():
            i0, i1, strides = i0[k], i1[k], self.strides
            idx, sign = torch.zeros((k.numel(), 1), dtype=torch.int64), torch.ones(1, dtype=torch.int64)
            for d in range(self.n):  # the corners' indices into S and their signs, axis by axis
                pair = torch.stack([i0[:, d] * strides[d], (i1[:, d] + 1) * strides[d]], 1)
                idx = (idx.unsqueeze(2) + pair.unsqueeze(1)).reshape(k.numel(), -1)
                sign = (sign.unsqueeze(1) * torch.tensor([-1, 1])).reshape(-1)
            out[k] = (S[idx] * sign).sum(1) == (i1 - i0 + 1).prod(1)
        return out


def _in_core(sets, L, U) -> torch.Tensor:
    """Does each box [L, U] lie in one of the core's sets {fn <= level} (`_functions`; the
    caller makes sure that the box lies in X)? Only boxes whose centre lies in a set are
    bounded for it (the others cannot lie in it)."""
    ok = torch.zeros(L.shape[0], dtype=torch.bool)
    c = (L + U) / 2
    for fn, level in sets:
        with torch.no_grad():
            try_ = (~ok & (fn(torch.nan_to_num(c)) <= level) & torch.isfinite(c).all(1)).nonzero()[:, 0]
        if try_.numel():
            ok[try_] = fn.bounds(L[try_], U[try_])[1] <= level
    return ok


def _functions(system: System, core: Core) -> list:
    """The core's sets as (bounded function, level): V_P first (a set of R^n), then W_N and
    L where certified (sets of X)."""
    from ..enclosures.netbounds import NetworkFunction
    from .quadratic import quadratic_form

    sets = [(SymbolicFunction(quadratic_form(np.asarray(core.P), system.states), system.states, "V_P"), core.c2)]
    if core.mlp is not None and math.isfinite(core.w2):
        sets.append((NetworkFunction(core.mlp, "W", system.states, crown=False, name="W_N(x)"), core.w2))
    if core.lyapunov is not None and math.isfinite(core.level):
        sets.append((SymbolicFunction(core.lyapunov, system.states, "L"), core.level))
    return sets


def _quadratic_inside(aff, P: torch.Tensor, level: float, which: torch.Tensor) -> torch.Tensor:
    """Which of the affine enclosures `which` lie in {x^T P x <= level}, by
    `Affine.quadratic_max`. That bound is at least V_P at a point of the set, c + Q mid(S),
    so an enclosure whose point has V_P above the level (with a relative 1e-6 for rounding)
    cannot pass it, and is not bounded: most enclosures, far from the core; the answer is
    the same."""
    out = torch.zeros_like(which)
    if level > 0 and bool(which.any()):
        k = which.nonzero()[:, 0]
        x = aff.c[k] + torch.einsum("bij,bj->bi", aff.Q[k], (aff.slo[k] + aff.shi[k]) / 2)
        k = k[((x @ P) * x).sum(1) <= level * (1 + 1e-6)]
        if k.numel():
            out[k] = aff.take(k).quadratic_max(P) <= level
    return out


def _screen(system: System, sets, lo, hi, steps: int, hop: int) -> torch.Tensor:
    """Which cells' centres reach the core in plain float64 simulation within `steps` steps,
    safe all along (g < 1 at every state before) and never more than `hop` steps in a row
    outside X? Only those cells can join: a cell joins only if all its points, its centre
    among them, are in the safe DOA, and a cell of round r reaches the core in r hops of at
    most m = `hop` steps, each ending in X (in a cell of an earlier round, or in the core).
    With steps = rounds * m the screen drops no cell that could join; it is a filter, not a
    proof either way: a centre it misjudges only costs its cell, which then is never bounded."""
    x = (lo + hi) / 2
    idx = torch.arange(x.shape[0])
    tlo, thi = torch.from_numpy(system.lo), torch.from_numpy(system.hi)
    f = system.nominal().f_torch  # with disturbances: theta at Theta's centre, one of the sequences a cell must survive
    out_for = torch.zeros(x.shape[0], dtype=torch.int64)  # consecutive steps outside X
    arrived = torch.zeros(x.shape[0], dtype=torch.bool)
    (V, c2), *rest = sets
    with torch.no_grad():
        for _ in range(steps + 1):
            inX = ((x >= tlo) & (x <= thi)).all(1)
            there = V(x) <= c2
            for fn, level in rest:
                there |= inX & (fn(torch.nan_to_num(x)) <= level)
            arrived[idx[there]] = True
            out_for = torch.where(inX, 0, out_for + 1)
            go = ~there & (system.g_torch(x) < 1) & (out_for <= hop) & torch.isfinite(x).all(1)
            idx, x, out_for = idx[go], x[go], out_for[go]
            if not idx.numel():
                break
            x = f(x)
    return arrived


def _bound(system: System, core: Core, settings: Growth, shape: tuple, todo: torch.Tensor, bar=None,
           marked: torch.Tensor | None = None, held: bool = False):
    """The bounding stage on the cells `todo` (flat indices of the grid `shape`): the cells
    inside the core; the cells whose enclosure [f^j](B) reaches the core directly, with their
    j; and the candidates left, as their usable steps (safe so far and inside X): for each,
    the cell, j and the cell ranges [f^j](B) meets (ragged: only the usable steps are
    kept, the memory of the rounds). A cell stops stepping at the first j that reaches the
    core, or lands in cells already `marked` (the region of the coarser grids, on a split: the
    first round joins it at that j, as the marks only grow), once it leaves S, or once its
    enclosure is wider than `width_cap` times the side of X; with `screen`, only the cells
    whose centre `_screen` admits are stepped at all. `held` (a controlled growth: `system`
    is the map of one control held): the enclosures on the way must lie in X too."""
    t0 = time.perf_counter()
    grid, reach = _Grid(system, shape), Reach(system, affine=settings.affine, order=settings.order, within=held)
    S = grid.table(marked) if marked is not None and bool(marked.any()) else None
    sets = _functions(system, core)
    P = torch.as_tensor(np.asarray(core.P, dtype=np.float64))
    m, B = settings.steps, settings.batch
    side = torch.from_numpy(system.hi - system.lo)
    pad, cap = settings.pad * side, settings.width_cap * side
    itype = torch.int16 if max(grid.shape) < 2**15 else torch.int32  # memory
    ctype = torch.int32 if grid.size < 2**31 else torch.int64
    inner, first, steps, screened = [], [], [], 0
    for s in range(0, todo.numel(), B):
        flat = todo[s:s + B]
        lo, hi = grid.boxes(flat)
        inside = _in_core(sets, lo, hi)
        inner.append(flat[inside])
        keep = ~inside
        if settings.screen:
            keep[keep.clone()] = _screen(system, sets, lo[keep], hi[keep],
                                         min(settings.screen, settings.rounds * m), m)
            screened += int((~inside).sum() - keep.sum())
        flat, lo, hi = flat[keep], lo[keep], hi[keep]
        best = torch.zeros(flat.shape[0], dtype=torch.int16)
        r0 = torch.zeros((flat.shape[0], m, system.n), dtype=itype)
        r1 = torch.zeros_like(r0)
        ok = torch.zeros((flat.shape[0], m), dtype=torch.bool)

        def visit(j, idx, L, U, safe, aff):
            L, U = L - pad, U + pad
            i0, i1, inX = grid.ranges(L, U)
            good = safe & inX
            direct = good & _in_core(sets, L, U)
            if aff is not None:  # the affine form itself inside {V_P <= c2}: tighter than its hull
                direct |= _quadratic_inside(aff, P, core.c2 * (1 - V_MARGIN), good & ~direct)
            best[idx[direct]] = j
            r0[idx, j - 1], r1[idx, j - 1], ok[idx, j - 1] = i0.to(itype), i1.to(itype), good
            stop = direct | ~((U - L) <= cap).all(1)
            if S is not None:  # landed in the coarser grids' region: the first round joins it at j
                stop |= good & grid.covered(S, i0, i1)
            return stop

        if flat.numel():
            reach.run(lo, hi, m, visit)
        hit = best > 0
        first.append((flat[hit], best[hit]))
        ok[hit] = False  # a cell that reached the core directly is no candidate
        row, j = ok.nonzero(as_tuple=True)  # by cell, then by step
        steps.append((flat[row].to(ctype), (j + 1).to(torch.int16), r0[row, j], r1[row, j]))
        if bar is not None:
            bar.update(int(keep.numel()))
    return (torch.cat(inner), torch.cat([f for f, _ in first]), torch.cat([j for _, j in first]),
            _cat(steps), screened, time.perf_counter() - t0)


def _cat(parts: list) -> tuple:
    """Tuples of tensors joined field by field."""
    return tuple(torch.cat(t) for t in zip(*parts))


def _border(mask: torch.Tensor) -> torch.Tensor:
    """The cells outside `mask` that touch it (a face, an edge or a corner)."""
    near = mask.clone()
    for d in range(mask.dim()):
        k, was = mask.shape[d], near.clone()
        near.narrow(d, 1, k - 1).logical_or_(was.narrow(d, 0, k - 1))
        near.narrow(d, 0, k - 1).logical_or_(was.narrow(d, 1, k - 1))
    return near & ~mask


def _bound_all(maps, core, settings, shape, todo, progress, cluster, s, marked=None, held=False):
    """`_bound` on the cells `todo` for each map of `maps` (the system; with inputs, the
    system at each candidate control), here or in `cluster.pieces` parts with `cluster.map`
    (on its workers); the parts and the maps joined, each candidate's steps keyed
    j * len(maps) + k for map k, so that the rounds take a cell's smallest j, then its first
    control."""
    K, out = len(maps), []
    for k, system in enumerate(maps):
        if cluster is None:
            with tqdm(total=todo.numel(), desc=f"growth: cells bounded (split {s})" + (f", control {k + 1}/{K}" if K > 1 else ""),
                      unit="cell", disable=not progress) as bar:
                parts = [_bound(system, core, settings, shape, todo, bar, marked, held)]
        else:
            items = [(system, core, settings, shape, p, None, marked, held)
                     for p in torch.tensor_split(todo, min(cluster.pieces, todo.numel()))]
            parts = cluster.map(_bound, items, f"growth: cell parts bounded (split {s})", progress)
        inner, fflat, fj = (torch.cat(t) for t in list(zip(*parts))[:3])
        cell, j, i0, i1 = _cat([p[3] for p in parts])
        out.append((inner, fflat, fj.int() * K + k, (cell, j.int() * K + k, i0, i1), sum(p[4] for p in parts),
                    [p[5] for p in parts]))
    inner = out[0][0]  # the cells inside the core: the same for every map
    fflat, fkey = torch.cat([o[1] for o in out]), torch.cat([o[2] for o in out])
    if K > 1 and fflat.numel():  # a cell reached directly under several controls: its smallest key
        none = torch.iinfo(torch.int32).max
        best = torch.full((int(fflat.max()) + 1,), none, dtype=torch.int32)
        best.scatter_reduce_(0, fflat.long(), fkey, "amin")
        fflat = (best < none).nonzero()[:, 0].to(fflat.dtype)
        fkey = best[fflat.long()]
    return (inner, fflat, fkey, _cat([o[3] for o in out]), sum(o[4] for o in out), [t for o in out for t in o[5]])


def grow_region(system: System, core: Core, settings: Growth = Growth(), progress: bool = False,
                cluster=None, controls=None) -> GrownRegion:
    """Grow the certified core over a grid of cells by verified backward reachability (see the
    module docstring), then, `settings.split` times, over the children of the border cells
    that did not join. Deterministic: bounded by counts (cells, steps, rounds), not by time.
    With a `cluster` (`safedoa.search.cluster.Cluster`, or any object with `pieces` and an
    ordered `map(task, items, desc, progress)`), the bounding stage (every cell's enclosures,
    most of the work) runs in `cluster.pieces` parts through its `map`, on its Dask
    workers; the rounds, table lookups on the grid, run here. The result is the same.

    `controls` (a system with inputs: candidate values u (K, m) in U): a cell joins with j
    steps under one constant control held, the smallest j, then the first candidate, whose
    enclosures [f_u^i](B), i < j, lie in S and [f_u^j](B) in X and in the core or in the
    cells of earlier rounds (the book's chapter 11; `default_steps`: j = 1 in 2-D, where the
    feedback u_C of the cell is memoryless; the enclosures on the way lie in X as well, so
    that the closed loop stays in S and X); each cell records its control's index and j."""
    t0 = time.perf_counter()
    settings = settings.resolved(system)  # with inputs: their horizon (`default_steps`)
    held = controls is not None
    if held:
        controls = np.asarray(controls, float).reshape(-1, len(system.inputs))
        maps = [system.at_input(u) for u in controls]
        settings = dataclasses.replace(settings, screen=0)  # the screen simulates one map: no filter across controls
        system = maps[0]
    else:
        maps = [system]
    base, B = settings.grid(system), settings.batch
    levels, per_round, times = [], [], {"bound_s": 0.0, "rounds_s": 0.0, "parts_s": []}
    r, fixed, stop, screened, marked = 0, False, "", 0, None
    try:  # Ctrl-C or a failure after the first bounding keeps the rounds done: a prefix of them is a safe ROA too
        for s in range(settings.split + 1):
            grid = _Grid(system, tuple(k << s for k in base))
            if s == 0:
                todo, marked = torch.arange(grid.size), torch.zeros(grid.size, dtype=torch.bool)
            else:  # the children of the border cells
                parent = marked.reshape([k << (s - 1) for k in base])
                todo = refine(_border(parent)).reshape(-1).nonzero()[:, 0]
                marked = refine(parent).reshape(-1)
            if not todo.numel():
                break
            tb = time.perf_counter()
            try:
                inner, fflat, fkey, steps, out, part_s = _bound_all(maps, core, settings, grid.shape, todo,
                                                                    progress, cluster, s, marked, held)
            finally:
                times["bound_s"] += time.perf_counter() - tb
            tr = time.perf_counter()
            screened += out
            times["parts_s"] += part_s
            round_of = torch.full((grid.size,), -1, dtype=torch.int32)  # -1: not recorded on this grid
            key_of = torch.zeros(grid.size, dtype=torch.int32)  # j * len(maps) + the control's index
            levels.append((s, round_of, key_of))
            round_of[inner] = 0
            marked[inner] = True
            if fflat.numel():
                key_of[fflat], round_of[fflat] = fkey, r + 1
                marked[fflat] = True
                r += 1
                per_round.append(int(fflat.numel()))
            if len(maps) > 1:  # a cell that joined under one control is no candidate under another
                keep = ~marked[steps[0].long()]
                steps = tuple(t[keep] for t in steps)
            fixed = False
            while True:
                if r >= settings.rounds:
                    stop = f"round limit ({settings.rounds}) reached before the fixed point"
                    break
                S, (cell, j, i0, i1) = grid.table(marked), steps
                none = torch.iinfo(torch.int32).max
                added = torch.full((grid.size,), none, dtype=torch.int32)  # each cell's first covered key
                for a in range(0, cell.numel(), 4 * B):
                    sl = slice(a, a + 4 * B)
                    cov = grid.covered(S, i0[sl], i1[sl])
                    added.scatter_reduce_(0, cell[sl][cov].long(), j[sl][cov], "amin")
                new = (added < none).nonzero()[:, 0]
                if not new.numel():
                    fixed = True
                    break
                key_of[new] = added[new]
                round_of[new] = r + 1  # one operation: a round joins whole or not at all
                marked[new] = True
                r += 1
                per_round.append(int(new.numel()))
                keep = ~marked[cell.long()]  # the steps of the candidates left
                steps = tuple(t[keep] for t in steps)
                if progress:
                    tqdm.write(f"growth round {r} (split {s}): {per_round[-1]} cells added")
            times["rounds_s"] += time.perf_counter() - tr
            if stop:
                break
    except KeyboardInterrupt:
        if not levels:
            raise
        stop = f"interrupted after round {r}; the cells of the rounds before are kept"
    except Exception as exc:  # noqa: BLE001  (kept, said in `stop`, and the caller exits non-zero)
        if not levels:
            raise
        stop = f"failed after round {r} ({type(exc).__name__}: {exc}); the cells of the rounds before are kept"
    parts, K = [], len(maps)
    for s, round_of, key_of in levels:
        member = (round_of >= 0).nonzero()[:, 0]
        key, rounds = key_of[member].numpy(), round_of[member].numpy().astype(np.int32)
        parts.append((member.numpy().astype(np.int64), rounds, (key // K).astype(np.int16),
                      np.full(member.numel(), s, np.int8), np.where(rounds > 0, key % K, -1).astype(np.int16)))
    index, rounds, steps, splits, control = (np.concatenate(a) for a in zip(*parts))
    cells = Cells(system.lo.copy(), system.hi.copy(), base, index, rounds, steps, splits,
                  None if controls is None else control)
    times["total_s"] = time.perf_counter() - t0
    return GrownRegion(cells, settings, r, per_round, fixed, times, stop, screened, controls)
