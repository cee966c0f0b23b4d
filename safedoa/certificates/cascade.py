"""Compositional certificates from nested robust invariant sets per block (the book's
chapter 18, "Networks: nested robust invariant sets", Proposition 8).

A network x = (x_1, ..., x_p), x_i+ = f_i(x_i, x_{N(i)}), each block small (2 or 3 states).
Each block gets nested boxes B_i^a = sigma^a X_i, a = 0..L (X_i: the block's side of X), and
for each own level a and neighbour level b a set of cells A_i^a(b) of a grid over B_i^a,
computed with every neighbour state read by f_i ranging over its box B_j^b (interval
arithmetic, outward rounded), such that

1. A_i^a(b) is safe (g < 1 on every cell) and invariant: f_i(A_i^a(b), B^b_{N(i)}) ⊂ A_i^a(b);
2. every trajectory of block i from A_i^a(b), its neighbours anywhere in their boxes B^b at
   every step, enters Y_i^a(b) and stays there: Y_i^a(b) is invariant too, inside
   (1 - room) B_i^(a+1) and, where that set is computed, inside A_i^(a+1)(b);
3. `cov`[a, b, c] records that Y_i^a(b) is covered by the cells of A_i^(a+1)(c).

A state x is certified when some level vector (a_i, b_i), with x_i in A_i^(a_i)(b_i) and
b_i <= a_j for every neighbour j, is carried to level L for every block by the moves of the
game: a block at (a, b), a < L, ends in Y_i^a(b) and counts as level a + 1 (Y lies in
B^(a+1)); it moves on to (a + 1, c) when cov[a, b, c] holds and c is at most every
neighbour's level. Each move is what the trajectory does after a finite time, so all blocks
end in B^L, which lies in the small-gain core of `safedoa.certificates.compose` (a safe ROA);
along the way every block is in a safe set. The region is a union of products of cell sets,
decided point by point. Only neighbour levels b within `band` of a are computed (the others
count as empty sets: fewer moves, never a wrong one).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from ..enclosures.bounds import SymbolicFunction
from ..problem.systems import InvalidSystem, System
from . import compose


@dataclass(frozen=True)
class CellGrid:
    """k^d cells over the box [lo, hi]."""

    lo: np.ndarray
    hi: np.ndarray
    k: int

    @property
    def edges(self) -> list[np.ndarray]:
        return [np.concatenate([[a], a + (b - a) * np.arange(1, self.k) / self.k, [b]]) for a, b in zip(self.lo, self.hi)]

    def cells(self) -> tuple[np.ndarray, np.ndarray]:
        e, d = self.edges, len(self.lo)
        sub = np.stack(np.meshgrid(*[np.arange(self.k)] * d, indexing="ij"), -1).reshape(-1, d)
        return (np.stack([e[t][sub[:, t]] for t in range(d)], 1), np.stack([e[t][sub[:, t] + 1] for t in range(d)], 1))

    def ranges(self, L: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Index ranges [i0, i1] of the cells that meet the boxes [L, U], and whether each box
        lies in [lo, hi] (NaN: no)."""
        e = self.edges
        inside = np.all((L >= self.lo) & (U <= self.hi), 1)
        i0 = np.stack([np.clip(np.searchsorted(e[t], L[:, t], side="right") - 1, 0, self.k - 1) for t in range(len(e))], 1)
        i1 = np.stack([np.clip(np.searchsorted(e[t], U[:, t], side="left") - 1, 0, self.k - 1) for t in range(len(e))], 1)
        return i0, i1, inside

    def covered(self, mask: np.ndarray, i0: np.ndarray, i1: np.ndarray, inside: np.ndarray) -> np.ndarray:
        """Are all cells of each range in `mask` (a summed-area table, 2^d corners)?"""
        d = len(self.lo)
        S = mask.reshape((self.k,) * d).astype(np.int64)
        for t in range(d):
            S = np.pad(S.cumsum(t), [(1, 0) if u == t else (0, 0) for u in range(d)])
        total = np.zeros(len(i0), np.int64)
        for c in range(2 ** d):
            pick = [(c >> t) & 1 for t in range(d)]
            idx = tuple(np.where(pick[t], i1[:, t] + 1, i0[:, t]) for t in range(d))
            total += (-1) ** (d - sum(pick)) * S[idx]
        return inside & (total == np.prod(i1 - i0 + 1, 1))

    def find(self, x: np.ndarray) -> np.ndarray:
        """The flat index of a cell holding each point (-1: outside the box)."""
        e = self.edges
        sub = np.stack([np.clip(np.searchsorted(e[t], x[:, t], side="right") - 1, 0, self.k - 1) for t in range(len(e))], 1)
        flat = np.ravel_multi_index(tuple(sub.T), (self.k,) * len(e))
        return np.where(np.all((x >= self.lo) & (x <= self.hi), 1), flat, -1)


@dataclass(frozen=True)
class Block:
    """Block i: its map f_i, its states, the neighbour states f_i reads (as (block, position)),
    its obstacles."""

    f: tuple
    own: tuple
    reads: tuple        # the neighbour symbols f_i reads
    where: tuple        # for each: (block j, its position in block j)
    g: tuple


def blocks(system: System, net: compose.Interconnection) -> list[Block]:
    out = []
    for i, b in enumerate(net.blocks):
        own = tuple(system.states[k] for k in b)
        f = tuple(system.f[k] for k in b)
        read = sorted(set().union(*(e.free_symbols for e in f)) - set(own), key=str)
        where = []
        for v in read:
            k = system.states.index(v)
            j = next(j for j, bj in enumerate(net.blocks) if k in bj)
            where.append((j, list(net.blocks[j]).index(k)))
        out.append(Block(f, own, tuple(read), tuple(where), tuple(g for g in system.g if g.free_symbols <= set(own))))
    return out


def _images(fs, gs, grid: CellGrid, dlo: np.ndarray, dhi: np.ndarray):
    """(i0, i1, ok) of the one-step images of the grid's cells, neighbours in [dlo, dhi]; ok:
    the cell is safe and its image lies in the grid's box."""
    clo, chi = grid.cells()
    N = len(clo)
    lo = torch.as_tensor(np.concatenate([clo, np.broadcast_to(dlo, (N, len(dlo)))], 1))
    hi = torch.as_tensor(np.concatenate([chi, np.broadcast_to(dhi, (N, len(dhi)))], 1))
    B = [F.bounds(lo, hi) for F in fs]
    L = np.stack([b[0].numpy() for b in B], 1)
    U = np.stack([b[1].numpy() for b in B], 1)
    i0, i1, inside = grid.ranges(L, U)
    ok = inside.copy()
    for G in gs:
        ok &= G.bounds(lo, hi)[1].numpy() < 1
    return i0, i1, ok


def invariant(grid: CellGrid, im, K: np.ndarray) -> np.ndarray:
    """The largest subset of the cells K whose images (`_images`) it covers."""
    K = K & im[2]
    while True:
        new = K & grid.covered(K, *im[:2], im[2])
        if new.sum() == K.sum():
            return K
        K = new


def reach(grid: CellGrid, im, K: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Y and the cells of K whose images lie in Y and the cells added before (rounds to a
    fixed point): every trajectory from them enters Y."""
    R = Y.copy()
    while True:
        new = R | (K & grid.covered(R, *im[:2], im[2]))
        if new.sum() == R.sum():
            return R
        R = new


def block_sets(block: Block, boxes: list, i: int, L: int, cells: int, band: int, room: float = 0.05):
    """For block i: the masks A[a][b] (packed bits; None: not computed, empty) and cov
    (module docstring), for |a - b| <= `band` only. `boxes[j][a]`: (lo, hi) of B_j^a for
    every block j."""
    syms = (*block.own, *block.reads)
    fs = [SymbolicFunction(e, syms, "f") for e in block.f]
    gs = [SymbolicFunction(g, syms, "g") for g in block.g]
    nb = L + 1 if block.reads else 1
    A = [[None] * nb for _ in range(L + 1)]
    cov = np.zeros((L + 1, nb, nb), bool)
    for a in range(L, -1, -1):
        grid = CellGrid(*boxes[i][a], cells)
        clo, chi = grid.cells()
        nlo, nhi = boxes[i][min(a + 1, L)]
        inner = np.all((clo >= (1 - room) * nlo) & (chi <= (1 - room) * nhi), 1)  # room for the next grid
        if a < L:
            nxt = CellGrid(nlo, nhi, cells)
            ranges = nxt.ranges(clo, chi)
        for b in range(nb) if nb == 1 else range(max(0, a - band), min(L, a + band) + 1):
            dlo = np.array([boxes[j][b][0][c] for j, c in block.where])
            dhi = np.array([boxes[j][b][1][c] for j, c in block.where])
            im = _images(fs, gs, grid, dlo, dhi)
            inv = invariant(grid, im, np.ones(len(clo), bool))
            if a == L:
                A[a][b] = inv
                continue
            # Y: invariant, inside B^(a+1), and inside A^(a+1)(b) where that set was computed
            there = inner if A[a + 1][b] is None else inner & nxt.covered(A[a + 1][b], *ranges)
            Y = invariant(grid, im, inv & there)
            A[a][b] = reach(grid, im, inv, Y) if Y.any() else np.zeros_like(inv)
            if Y.any():
                i0, i1, inside = (r[Y] for r in ranges)
                for c in range(b, nb):
                    cov[a, b, c] = A[a + 1][c] is not None and bool(nxt.covered(A[a + 1][c], i0, i1, inside).all())
    return [[None if m is None else np.packbits(m) for m in row] for row in A], cov


@dataclass(frozen=True)
class Cascade:
    """A certificate of nested robust invariant sets (module docstring); `member(x)` decides
    the region point by point."""

    system: System
    net: compose.Interconnection
    sigma: float
    L: int
    cells: int
    boxes: tuple     # boxes[i][a] = (lo, hi) of B_i^a
    sets: tuple      # sets[i][a][b]: A_i^a(b), packed bits over the grid of B_i^a
    cov: tuple       # cov[i][a, b, c]: Y_i^a(b) inside A_i^(a+1)(c)
    core: np.ndarray  # the small-gain core's radii (compose.find_core), B_i^L inside {r_i <= core_i}
    local: tuple      # the blocks' quadratic levels r_i (compose.Local) the core is stated in
    seconds: dict

    def contains(self, i: int, a: int, b: int, xi: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """Is each point xi (batch, n_i) of block i in A_i^a(b)? (A block that reads no
        neighbour has one set per level.) `idx`: the points' cells on the grid of B_i^a, if
        known (`CellGrid.find`)."""
        bits = self.sets[i][a][b if len(self.sets[i][a]) > 1 else 0]
        out = np.zeros(len(xi), bool)
        if bits is not None:
            idx = CellGrid(*self.boxes[i][a], self.cells).find(xi) if idx is None else idx
            hit = idx >= 0
            out[hit] = (bits[idx[hit] >> 3] >> (7 - (idx[hit] & 7))) & 1
        return out

    def core_quadratic(self) -> tuple[np.ndarray, float]:
        return compose.core_quadratic(self.system, self.net, self.local, self.core)

    def levels(self, x: np.ndarray) -> list[np.ndarray]:
        """For each block i, (batch, L + 1, L + 1): is x_i in A_i^a(b)?"""
        R, out = range(self.L + 1), []
        for i, b in enumerate(self.net.blocks):
            xi = x[:, list(b)]
            idx = [CellGrid(*self.boxes[i][a], self.cells).find(xi) for a in R]
            out.append(np.stack([np.stack([self.contains(i, a, c, xi, idx[a]) for c in R], 1) for a in R], 1))
        return out

    def member(self, x) -> np.ndarray:
        """Is each point of x (batch, n) certified: the greatest consistent start (a_i, b_i),
        then every move of the game (module docstring), all blocks at level L?"""
        x = np.asarray(x, dtype=float)
        M, p, L = self.levels(x), len(self.net.blocks), self.L
        N = len(x)
        reads = [list(r) for r in self.net.reads]
        rows = np.arange(N)
        a = np.full((N, p), L)
        some = [np.cumsum(m, 2) > 0 for m in M]  # some[i][:, a, b]: x_i in A_i^a(b') for some b' <= b

        def cap(a):
            return np.stack([a[:, r].min(1) if r else np.full(N, L) for r in reads], 1)

        while True:  # the greatest consistent own levels: a_i <= the largest a with some b <= min_j a_j
            bmax = cap(a)
            new = a.copy()
            for i in range(p):
                good = some[i][rows[:, None], np.arange(L + 1)[None], np.maximum(bmax[:, i], 0)[:, None]] & \
                    (np.arange(L + 1)[None] <= a[:, i:i + 1]) & (a[:, i:i + 1] >= 0)
                new[:, i] = np.where(good.any(1), L - np.argmax(good[:, ::-1], 1), -1)
            new = np.where((new < 0).any(1, keepdims=True), -1, new)
            if np.array_equal(new, a):
                break
            a = new
        alive = (a >= 0).all(1)
        a = np.maximum(a, 0)
        bmax = cap(a)
        b = np.zeros_like(a)
        for i in range(p):
            ok = M[i][rows[:, None], a[:, i][:, None], np.arange(L + 1)[None]] & (np.arange(L + 1)[None] <= bmax[:, i:i + 1])
            b[:, i] = L - np.argmax(ok[:, ::-1], 1)
            alive &= ok.any(1)
        while True:  # the moves: a block at (a, b), a < L, ends in Y^a(b), inside B^(a+1)
            lev = np.where(a < L, a + 1, L)
            old = a.copy()
            for i in range(p):
                if len(self.sets[i][0]) == 1:
                    go = (a[:, i] < L) & self.cov[i][np.minimum(a[:, i], L), 0, 0]
                    a[go, i] += 1
                    continue
                cap_i = cap(lev)[:, i]
                c = np.arange(L + 1)[None]
                ok = self.cov[i][np.minimum(a[:, i], L)[:, None], b[:, i][:, None], c] & (c <= cap_i[:, None]) & \
                    (a[:, i] < L)[:, None]
                go = ok.any(1)
                b[go, i] = L - np.argmax(ok[go][:, ::-1], 1)
                a[go, i] += 1
                lev[:, i] = np.where(a[:, i] < L, a[:, i] + 1, L)
            if np.array_equal(old, a):
                break
        lev = np.where(a < L, a + 1, L)
        return alive & (lev == L).all(1)


def certify(system: System, subsystems=None, sigma: float = 0.85, cells: int = 300, band: int = 3,
            progress: bool = True, cluster=None) -> Cascade:
    """The certificate of `system` (module docstring): counts only (`cells` per axis of each
    level's grid; the levels shrink by `sigma` until B^L lies in the small-gain core; sets
    for neighbour levels b within `band` of the own level a). With a
    `cluster` (`safedoa.search.cluster.Cluster`), one task per block."""
    if not 0 < sigma < 1:
        raise ValueError(f"cascade: sigma must lie in (0, 1), got {sigma}")
    t0 = time.perf_counter()
    net = compose.interconnection(system, subsystems)
    local = compose.best_levels(system, net)
    core = compose.find_core(system, net, local, compose.safe_radii(system, net, local))[0]
    X = [(system.lo[list(b)], system.hi[list(b)]) for b in net.blocks]
    if any(np.any(lo > 0) or np.any(hi < 0) for lo, hi in X):
        raise InvalidSystem(f"system {system.name!r}: X does not contain the origin")
    L = 0
    while True:  # the first level whose boxes lie in the core's ellipses, every corner
        s = sigma ** L
        if all(float(compose.quadratic_max(Lc.P, s * lo[None], s * hi[None])[0]) <= c ** 2
               for Lc, (lo, hi), c in zip(local, X, core)):
            break
        L += 1
        if L > 200:
            raise InvalidSystem(f"system {system.name!r}: no level of the boxes fits the core")
    boxes = tuple(tuple((sigma ** a * lo, sigma ** a * hi) for a in range(L + 1)) for lo, hi in X)
    t1 = time.perf_counter()
    bl = blocks(system, net)
    items = [(bl[i], boxes, i, L, cells, band) for i in range(len(bl))]
    sets, cov = zip(*compose.per_block(block_sets, items, "cascade: blocks", progress, cluster))
    return Cascade(system, net, sigma, L, cells, boxes, tuple(sets), tuple(cov), core, tuple(local),
                   {"core": t1 - t0, "blocks": time.perf_counter() - t1})

