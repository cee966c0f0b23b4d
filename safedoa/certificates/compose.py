"""Compositional certificates for networks of small systems: local quadratic levels and a
comparison table in level space (the book's chapter 18, "Networks: a comparison in level
space", Propositions 5 to 7).

A network x = (x_1, ..., x_p), x_i in R^{n_i}, x_i+ = f_i(x_i, x_{N(i)}), where N(i) are the
blocks f_i reads (the interconnection graph). Each block has a local quadratic level
r_i(x_i) = sqrt(x_i^T P_i x_i), P_i from the discrete Lyapunov equation of its own
linearisation A_ii. Two proved relations make the certificate.

**The comparison table.** For radii a (own) and b_j (neighbours), with B_j(b) the bounding box
of {r_j <= b},

    T_i(a, b) >= sup { r_i(f_i(x_i, y)) : r_i(x_i) <= a, y_j in B_j(b_j) for j in N(i) },

bounded on a grid of bins (own radii fine, neighbour radii coarse) by outward-rounded interval
arithmetic over cells covering each annulus of {r_i <= a}. If every state of a trajectory at
step k lies in the product {r_i <= v_i^k}, the next lies in {r_i <= v_i^{k+1}} with
v_i^{k+1} = T_i(ceil v_i^k, ceil v_{N(i)}^k) (ceil: the bin edge above). This is the
discrete-time comparison lemma: v^k bounds the levels for ever, one step at a time.

**The core.** With w > 0 and s* > 0, Q(s) = {r_i <= s w_i for every i}. Let
m_ij >= || L_i^T J_ij L_j^{-T} ||_2 over the interval Jacobian J of f on the bounding box of
Q(s*) (P_i = L_i L_i^T). By the mean-value theorem f_i(x) = sum_j J*_ij x_j, so
r_i(f_i(x)) <= sum_j m_ij r_j(x_j) wherever block i and its neighbours lie in the bounding box
of Q(s*) (row i of J reads those blocks only). If lambda = max_i (M w)_i / w_i < 1 then
f(Q(s)) is in Q(lambda s) for every s <= s*: the weighted norm max_i r_i / w_i contracts by
lambda per step, and every trajectory from Q(s*) converges to 0. Q(s*) lies inside S. The
chain below takes the smaller of T_i and sum_j m_ij v_j wherever the latter holds.

**The region.** R = {x in X : the chain v^0 = r(x), v^{k+1} = T(ceil v^k) reaches the core
(v_i^k <= s* w_i for all i) within `steps` steps, each v^k inside the safe radii}. Every x in
R has a trajectory that stays in S (each product along the chain is safe) and enters the core,
so R is a safe ROA: a union of products of ellipses, decided point by point in level space.

Obstacles are local: each g_j may read the states of one block (a g across blocks is refused).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import sympy as sp
import torch
from scipy.linalg import solve_discrete_lyapunov
from tqdm import tqdm

from ..enclosures.bounds import SymbolicFunction, interval_extension
from ..problem.systems import InvalidSystem, System
from .quadratic import quadratic_form

#: relative margin for the float linear algebra that the interval arithmetic does not cover
#: (Cholesky factors, inverses, norms): every bound it touches is enlarged by it
MARGIN = 1e-9


@dataclass(frozen=True)
class Interconnection:
    """The blocks of a network (state indices) and, for each block, the other blocks its map
    reads (from the symbols of f)."""

    names: tuple[tuple[str, ...], ...]
    blocks: tuple[tuple[int, ...], ...]
    reads: tuple[tuple[int, ...], ...]

    def __str__(self) -> str:
        lines = []
        for i, (names, reads) in enumerate(zip(self.names, self.reads)):
            nb = ", ".join(str(j + 1) for j in reads) or "none"
            lines.append(f"block {i + 1} ({' '.join(names)}) reads blocks {nb}")
        return "\n".join(lines)

    def record(self) -> dict:
        return {"blocks": [list(b) for b in self.names], "reads": [[j + 1 for j in r] for r in self.reads]}


def interconnection(system: System, subsystems=None) -> Interconnection:
    """The interconnection graph of `system` split into `subsystems` (lists of state symbols
    or names; default: `system.subsystems`). Refused unless the blocks partition the states
    and every obstacle reads one block."""
    subsystems = subsystems if subsystems is not None else system.subsystems
    if not subsystems:
        raise InvalidSystem(f"system {system.name!r}: no subsystems: give subsystems=[[x1, y1], ...]")
    index = {str(s): k for k, s in enumerate(system.states)}
    blocks = []
    for b in subsystems:
        try:
            blocks.append(tuple(index[str(s)] for s in b))
        except KeyError as exc:
            raise InvalidSystem(f"system {system.name!r}: subsystem {list(map(str, b))} names {exc} that is not a state") from None
    flat = sorted(k for b in blocks for k in b)
    if flat != list(range(system.n)):
        raise InvalidSystem(f"system {system.name!r}: the subsystems must hold every state exactly once, got "
                            f"{[[str(system.states[k]) for k in b] for b in blocks]}")
    owner = {k: i for i, b in enumerate(blocks) for k in b}
    reads = []
    for i, b in enumerate(blocks):
        used = {owner[index[str(s)]] for k in b for s in system.f[k].free_symbols if str(s) in index}
        reads.append(tuple(sorted(used - {i})))
    for j, g in enumerate(system.g):
        touched = {owner[index[str(s)]] for s in g.free_symbols}
        if len(touched) > 1:
            raise InvalidSystem(f"system {system.name!r}: obstacle g[{j}] reads blocks {sorted(t + 1 for t in touched)}: "
                                "compositional certificates take obstacles of one block each")
    names = tuple(tuple(str(system.states[k]) for k in b) for b in blocks)
    return Interconnection(names, tuple(blocks), tuple(reads))


@dataclass(frozen=True)
class Local:
    """Block i's quadratic level r_i(x_i) = sqrt(x_i^T P x_i) and what bounds it."""

    P: np.ndarray
    kappa: np.ndarray   # half widths of the bounding box of {r_i <= 1}, enlarged by MARGIN
    rmax: float         # the largest radius whose bounding box lies in X

    def radius(self, x: np.ndarray) -> np.ndarray:
        return np.sqrt(np.maximum(np.einsum("bi,ij,bj->b", x, self.P, x), 0.0))


#: the tightness t tried for the local levels (`local_levels`)
TIGHTNESS = (0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0)


def local_levels(system: System, net: Interconnection, t: float) -> list[Local]:
    """For each block, P_i solving (A_ii / q)^T P_i (A_ii / q) - P_i = -I with
    q = rho_i + t (1 - rho_i), rho_i the spectral radius of A_ii (scaled to trace n_i): then
    ||A_ii||_{P_i} < q, close to rho_i for small t, at the price of a less round P_i. Refused
    where a block is not stable alone at the origin."""
    A = system.A
    out = []
    for i, b in enumerate(net.blocks):
        Aii = A[np.ix_(b, b)]
        rho = float(np.max(np.abs(np.linalg.eigvals(Aii))))
        if rho >= 1:
            raise InvalidSystem(f"system {system.name!r}: block {i + 1} ({' '.join(net.names[i])}) is not stable alone "
                                f"(spectral radius {rho:.6g} >= 1): its local quadratic level does not exist")
        q = rho + t * (1 - rho)
        P = solve_discrete_lyapunov(Aii.T / q, np.eye(len(b)))
        P = (P + P.T) / 2 * (len(b) / np.trace(P))
        kappa = np.sqrt(np.diag(np.linalg.inv(P))) * (1 + MARGIN)
        room = np.minimum(-system.lo[list(b)], system.hi[list(b)])
        out.append(Local(P, kappa, float(np.min(room / kappa))))
    return out


def best_levels(system: System, net: Interconnection) -> list[Local]:
    """The local levels of the tightness in TIGHTNESS whose gains at the origin have the
    smallest spectral radius (the small-gain margin)."""
    def radius(local):
        return float(np.max(np.abs(np.linalg.eigvals(gains(system, net, local, None)))))
    return min((local_levels(system, net, t) for t in TIGHTNESS), key=radius)


@dataclass(frozen=True)
class Comparison:
    """A compositional certificate: local levels, the comparison tables, the safe radii and
    the core (module docstring). `member(x)` decides R point by point."""

    system: System
    net: Interconnection
    local: tuple[Local, ...]
    own: tuple[np.ndarray, ...]     # own radius edges per block, own[i][0] = 0
    nb: tuple[np.ndarray, ...]      # neighbour radius edges per block
    table: tuple[np.ndarray, ...]   # table[i][a, b_1, ..., b_d]: the bound T_i at the bins' upper edges
    safe: np.ndarray                # radius per block below which the block's obstacles are avoided
    core: np.ndarray                # s* w_i
    gain: np.ndarray                # M on the bounding box of the core
    lam: float
    steps: int
    seconds: dict

    def radii(self, x: np.ndarray) -> np.ndarray:
        """(batch, p): r_i(x_i), rounded up by a relative 1e-12."""
        x = np.asarray(x, dtype=float)
        return np.stack([L.radius(x[:, list(b)]) for L, b in zip(self.local, self.net.blocks)], 1) * (1 + 1e-12)

    def chain(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(reached, steps): whether each level vector's chain reaches the core inside the safe
        radii, and after how many steps (-1 where it does not)."""
        v = np.array(v, dtype=float)
        ok = np.all(v <= self.safe, 1) & np.all(v <= [e[-1] for e in self.own], 1)
        done = ok & np.all(v <= self.core, 1)
        when = np.where(done, 0, -1)
        live = np.flatnonzero(ok & ~done)
        for k in range(1, self.steps + 1):
            if not len(live):
                break
            w = v[live]
            a = [np.searchsorted(e[1:], w[:, i]) for i, e in enumerate(self.own)]
            b = [np.minimum(np.searchsorted(e[1:], w[:, i]), len(e) - 2) for i, e in enumerate(self.nb)]
            inside = np.all([ai < len(e) - 1 for ai, e in zip(a, self.own)], 0)
            new = np.empty_like(w)
            for i, T in enumerate(self.table):
                ai = np.minimum(a[i], len(self.own[i]) - 2)
                new[:, i] = T[(ai, *(b[j] for j in self.net.reads[i]))]
            inner = w <= self.core   # the core's gains, where block i and its neighbours are inside
            for i, reads in enumerate(self.net.reads):
                near = inner[:, i] & np.all(inner[:, list(reads)], 1)
                new[near, i] = np.minimum(new[near, i], w[near] @ self.gain[i] * (1 + MARGIN))
            fine = inside & np.all(new <= self.safe, 1) & np.all(new <= [e[-1] for e in self.own], 1)
            v[live] = new
            there = fine & np.all(new <= self.core, 1)
            when[live[there]] = k
            live = live[fine & ~there]
        return when >= 0, when

    def member(self, x) -> np.ndarray:
        """Is each point of x (batch, n) in R (inside X, its chain reaching the core)?"""
        x = np.asarray(x, dtype=float)
        inX = np.all((x >= self.system.lo) & (x <= self.system.hi), 1)
        return inX & self.chain(self.radii(x))[0]

    def core_quadratic(self) -> tuple[np.ndarray, float]:
        return core_quadratic(self.system, self.net, self.local, self.core)


def core_quadratic(system: System, net: Interconnection, local, core: np.ndarray) -> tuple[np.ndarray, float]:
    """(P, c) with {x^T P x <= c} inside the core Q(s*): P = blockdiag(P_i / core_i^2), c = 1."""
    P = np.zeros((system.n, system.n))
    for L, b, c in zip(local, net.blocks, core):
        P[np.ix_(b, b)] = L.P / c**2
    return P, 1.0


def _box_grid(half: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The k^d cells of the box [-half, half] (lo, hi), d = len(half)."""
    edges = [np.linspace(-h, h, k + 1) for h in half]
    mesh = np.stack(np.meshgrid(*[np.arange(k)] * len(half), indexing="ij"), -1).reshape(-1, len(half))
    lo = np.stack([e[mesh[:, d]] for d, e in enumerate(edges)], 1)
    hi = np.stack([e[mesh[:, d] + 1] for d, e in enumerate(edges)], 1)
    return lo, hi


def _annuli(L: Local, own: np.ndarray, cells: int):
    """Cells covering each annulus own[a-1] < r <= own[a] of one block (the first: the disc):
    (lo, hi, bin) with bin = a - 1. Each annulus is covered by a grid of its own bounding box."""
    z = sp.symbols(f"z0:{len(L.P)}")
    V = SymbolicFunction(quadratic_form(L.P, z), z)
    k = max(2, round(cells ** (1 / len(L.P))))
    los, his, bins = [], [], []
    for a in range(1, len(own)):
        lo, hi = _box_grid(own[a] * L.kappa, k)
        vl, vu = V.bounds(torch.as_tensor(lo), torch.as_tensor(hi))
        keep = (vl.numpy() <= own[a] ** 2) & ((vu.numpy() >= own[a - 1] ** 2) if a > 1 else True)
        los.append(lo[keep]), his.append(hi[keep]), bins.append(np.full(int(keep.sum()), a - 1))
    return np.concatenate(los), np.concatenate(his), np.concatenate(bins)


def _binned_max(values: np.ndarray, bins: np.ndarray, nbins: int) -> np.ndarray:
    """max over rows of each bin (rows: the first axis), then running max over bins."""
    out = np.full((nbins,) + values.shape[1:], -np.inf)
    np.maximum.at(out, bins, values)
    return np.maximum.accumulate(out, axis=0)


def remainder(system: System, net: Interconnection, i: int) -> list[sp.Expr]:
    """N_i = f_i(x) - sum_j A_ij x_j over the blocks j in {i} and N(i), with A's float
    entries as exact rationals: f_i = the linear part + N_i holds exactly."""
    A = system.A
    cols = [k for j in (i, *net.reads[i]) for k in net.blocks[j]]
    return [sp.expand(system.f[k] - sum(sp.Rational(float(A[k, m])) * system.states[m] for m in cols))
            for k in net.blocks[i]]


def quadratic_max(P: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max of v^T P v over each box [lo, hi] (rows): at a vertex (P is positive definite),
    evaluated in floats and enlarged by MARGIN."""
    d = lo.shape[1]
    best = np.zeros(len(lo))
    for c in range(2 ** d):
        v = np.where([(c >> k) & 1 for k in range(d)], hi, lo)
        best = np.maximum(best, np.einsum("bi,ij,bj->b", v, P, v))
    return best * (1 + MARGIN)


def comparison_table(system: System, net: Interconnection, local: list[Local], i: int, own: np.ndarray,
                     nb: list[np.ndarray], gain: np.ndarray, cells: int, chunk: int = 400_000) -> np.ndarray:
    """T_i on the bins (module docstring): own radius bins x each neighbour's radius bins, as
    T_i(a, b) = m_ii a + sum_j m_ij b_j + nu_i(a, b) with m the gains at the origin (the linear
    part, bounded on the ellipses themselves) and nu_i >= r_i(N_i) over cells covering
    {r_i <= a} times the neighbours' boxes (interval arithmetic)."""
    b, reads = net.blocks[i], net.reads[i]
    N = remainder(system, net, i)
    used = set().union(*(e.free_symbols for e in N))
    nl = [j for j in reads if any(system.states[k] in used for k in net.blocks[j])]   # neighbours N_i reads
    states = [system.states[k] for k in b] + [system.states[k] for j in nl for k in net.blocks[j]]
    lo, hi, bins = _annuli(local[i], own, cells)
    combos = np.stack(np.meshgrid(*[np.arange(len(nb[j]) - 1) for j in nl], indexing="ij"), -1).reshape(-1, len(nl)) \
        if nl else np.zeros((1, 0), dtype=int)
    half = np.array([np.concatenate([np.zeros(0)] + [nb[j][c[t] + 1] * local[j].kappa for t, j in enumerate(nl)])
                     for c in combos]).reshape(len(combos), -1)
    upper = np.empty((len(lo), len(combos)))
    rows = max(1, chunk // len(combos))
    for s in range(0, len(lo), rows):
        m = min(rows, len(lo) - s)
        L = torch.as_tensor(np.concatenate([np.repeat(lo[s:s + m], len(combos), 0), np.tile(-half, (m, 1))], 1))
        H = torch.as_tensor(np.concatenate([np.repeat(hi[s:s + m], len(combos), 0), np.tile(half, (m, 1))], 1))
        ivs = [interval_extension(e, states, L, H) for e in N]
        nlo = np.stack([iv.lo.numpy() for iv in ivs], 1)
        nhi = np.stack([iv.hi.numpy() for iv in ivs], 1)
        upper[s:s + m] = quadratic_max(local[i].P, nlo, nhi).reshape(m, len(combos))
    nu = np.sqrt(_binned_max(upper, bins, len(own) - 1)) * (1 + MARGIN)
    nu = nu.reshape((len(own) - 1,) + tuple(len(nb[j]) - 1 for j in nl))
    # broadcast over the neighbours N_i reads only linearly, then add the linear part
    shape = (len(own) - 1,) + tuple(len(nb[j]) - 1 for j in reads)
    nu = nu.reshape((len(own) - 1,) + tuple(len(nb[j]) - 1 if j in nl else 1 for j in reads))
    T = gain[i, i] * own[1:].reshape((-1,) + (1,) * len(reads)) + np.broadcast_to(nu, shape)
    for t, j in enumerate(reads):
        T = T + gain[i, j] * nb[j][1:].reshape((1,) * (1 + t) + (-1,) + (1,) * (len(reads) - t - 1))
    return T * (1 + MARGIN)


def safe_radius(system: System, net: Interconnection, L: Local, i: int, own: np.ndarray, cells: int) -> float:
    """The largest own[a] such that every cell covering {r_i <= own[a]} avoids the block's
    obstacles (g_j < 1 proved by interval arithmetic); the whole range without obstacles."""
    states = [system.states[k] for k in net.blocks[i]]
    mine = [g for g in system.g if g.free_symbols and g.free_symbols <= set(states)]
    if any(not g.free_symbols for g in system.g):
        raise InvalidSystem(f"system {system.name!r}: an obstacle reads no state")
    if not mine:
        return float(own[-1])
    lo, hi, bins = _annuli(L, own, cells)
    worst = np.full(len(lo), -np.inf)
    for g in mine:
        iv = interval_extension(g, states, torch.as_tensor(lo), torch.as_tensor(hi))
        worst = np.maximum(worst, iv.hi.numpy())
    bad = np.zeros(len(own) - 1, dtype=bool)
    np.logical_or.at(bad, bins, ~(worst < 1))
    first = int(np.argmax(bad)) if bad.any() else len(own) - 1
    return float(own[first])


def _block_norm(C_mid: np.ndarray, C_rad: np.ndarray) -> float:
    """An upper bound of ||C||_2 over the interval matrix mid +- rad: the largest singular
    value of mid (enlarged by MARGIN) plus sqrt(||rad||_1 ||rad||_inf) (a matrix below rad
    entrywise in magnitude has a norm below rad's, and Hoelder bounds that)."""
    if not C_mid.size:
        return 0.0
    return float(np.linalg.norm(C_mid, 2)) * (1 + MARGIN) + math.sqrt(C_rad.sum(0).max() * C_rad.sum(1).max()) * (1 + MARGIN)


def gains(system: System, net: Interconnection, local: list[Local], half: np.ndarray | None) -> np.ndarray:
    """M with m_ij >= ||L_i^T J_ij L_j^{-T}||_2 for J the interval Jacobian of f on the box
    [-half, half] (at the origin alone when half is None)."""
    p = len(net.blocks)
    if half is None:
        J_lo = J_hi = system.A
    else:
        t = torch.as_tensor(np.asarray(half, dtype=float))[None]
        J = [[interval_extension(e, system.states, -t, t) for e in row] for row in system.jacobian.tolist()]
        J_lo = np.array([[float(iv.lo[0]) for iv in row] for row in J])
        J_hi = np.array([[float(iv.hi[0]) for iv in row] for row in J])
    chol = [np.linalg.cholesky(L.P) for L in local]
    M = np.zeros((p, p))
    for i, bi in enumerate(net.blocks):
        for j in (i, *net.reads[i]):
            bj = net.blocks[j]
            lo, hi = J_lo[np.ix_(bi, bj)], J_hi[np.ix_(bi, bj)]
            mid, rad = (lo + hi) / 2, (hi - lo) / 2
            Li, Lj_inv = chol[i].T, np.linalg.inv(chol[j].T)
            C_mid = Li @ mid @ Lj_inv
            C_rad = np.abs(Li) @ rad @ np.abs(Lj_inv) + 1e-15 * (np.abs(Li) @ np.abs(mid) @ np.abs(Lj_inv))
            M[i, j] = _block_norm(C_mid, C_rad)
    return M


def find_core(system: System, net: Interconnection, local: list[Local], safe: np.ndarray,
              rounds: int = 40) -> tuple[np.ndarray, np.ndarray, float]:
    """(s* w, M, lambda): w the Perron vector of the gains at the origin, s* the largest scale
    (bisection over `rounds`) at which lambda < 1 and Q(s*) stays in X and in the safe radii,
    M the gains on the bounding box of Q(s*)."""
    M0 = gains(system, net, local, None)
    rho = float(np.max(np.abs(np.linalg.eigvals(M0))))
    if rho >= 1:
        raise InvalidSystem(f"system {system.name!r}: the local levels do not compose: the gains at the origin have "
                            f"spectral radius {rho:.6g} >= 1 (small-gain condition)")
    # the Perron vector of M0 + 1e-3 max(M0) (all ones): positive even where M0 is reducible
    ev_w, vec_w = np.linalg.eig(M0 + 1e-3 * M0.max())
    w = np.abs(vec_w[:, int(np.argmax(ev_w.real))].real)
    w = w / w.max()
    cap = min(min(L.rmax, s) / wi for L, s, wi in zip(local, safe, w))

    def at(s):
        return gains(system, net, local, _by_state(net, [s * wi * L.kappa for L, wi in zip(local, w)]))

    def lam(s):
        return float(np.max(at(s) @ w / w))

    lo, hi = 0.0, cap
    if lam(hi) < 1:
        lo = hi
    else:
        for _ in range(rounds):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if lam(mid) < 1 else (lo, mid)
    if lo == 0.0:
        raise InvalidSystem(f"system {system.name!r}: no core: the gains exceed 1 on every box tried")
    return lo * w, at(lo), lam(lo)


def _by_state(net: Interconnection, per_block: list[np.ndarray]) -> np.ndarray:
    out = np.zeros(sum(len(b) for b in net.blocks))
    for b, v in zip(net.blocks, per_block):
        out[list(b)] = v
    return out


def safe_radii(system: System, net: Interconnection, local: list[Local], own_bins: int = 400,
               cells: int = 256) -> np.ndarray:
    """`safe_radius` of every block, on `own_bins` radii from 0 to its rmax."""
    return np.array([safe_radius(system, net, L, i, np.linspace(0.0, L.rmax, own_bins + 1), cells)
                     for i, L in enumerate(local)])


def per_block(task, items: list, desc: str, progress: bool, cluster=None) -> list:
    """[task(*item) for item in items], here with a bar, or one task per item on the workers
    of a `cluster` (`safedoa.search.cluster.Cluster`): the same results, in order."""
    if cluster is None:
        return [task(*item) for item in tqdm(items, desc=desc, unit="block", disable=not progress, leave=False)]
    return cluster.map(task, items, desc=desc, progress=progress, unit="block")


def certify(system: System, subsystems=None, own_bins: int = 400, nb_bins: int = 24, cells: int = 256,
            steps: int = 2000, progress: bool = True, cluster=None) -> Comparison:
    """A compositional certificate of `system` (module docstring), counts only: `own_bins`
    radii per block for its own level, `nb_bins` for a neighbour's, `cells` grid cells per
    annulus' bounding box, `steps` the longest chain. With a `cluster`
    (`safedoa.search.cluster.Cluster`), the blocks' tables are computed on its workers, one
    task per block: the same numbers as in one process."""
    t0 = time.perf_counter()
    net = interconnection(system, subsystems)
    local = best_levels(system, net)
    nb = [np.linspace(0.0, L.rmax, nb_bins + 1) for L in local]
    safe = safe_radii(system, net, local, own_bins, cells)
    t1 = time.perf_counter()
    core, M, lam = find_core(system, net, local, safe)
    t2 = time.perf_counter()
    # own radii: 0, then geometric from half the core to rmax (a step of the chain gains a
    # factor below 1 only where the bins are finer than the contraction)
    own = [np.concatenate([[0.0], np.geomspace(c / 2, L.rmax, own_bins)]) for c, L in zip(core, local)]
    gain = gains(system, net, local, None)
    items = [(system, net, local, i, own[i], nb, gain, cells) for i in range(len(local))]
    tables = per_block(comparison_table, items, "comparison tables", progress, cluster)
    t3 = time.perf_counter()
    return Comparison(system, net, tuple(local), tuple(own), tuple(nb), tuple(tables), safe, core, M, lam, steps,
                      {"levels and safe radii": t1 - t0, "core": t2 - t1, "tables": t3 - t2})
