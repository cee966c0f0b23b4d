"""The controlled case (ours, beyond the paper; its second future work, Section XII; the book's
chapter 11): a certified inner estimate R of the safe null-controllability region N of
x+ = f(x, u), u in the box U, with the feedback kappa that realises it.

- The core: the linearisation's LQR feedback u = K x (`lqr`: the discrete Riccati equation
  of (A, B) = (D_x f, D_u f)(0, 0)), and the quadratic certificate of the closed loop
  x+ = f(x, K x) whose safe set carries the bound K x in U (`System.closed_loop`): on
  E = {V_P <= c2} the feedback is admissible, E is invariant and every trajectory from it
  stays safe and converges.
- The growth (`grow.grow_region` with `controls`): a cell C joins in round r when, for one
  candidate u_C in U (`candidates`) held for j steps, C and the enclosures [f_u^i](C),
  i < j, lie in S and [f_u^j](C) lies in X and in E or in the cells of rounds before r. By
  induction on the round, from x in C the control u_C held j steps puts the state in E or
  in a cell of an earlier round, safely, so after at most r holds the state is in E, where
  K x takes over.
- The feedback (`Controller`): kappa(x) = (K x, 1) on E, else (u_C, j) of the
  earliest-round cell that holds x (a point on shared faces takes the earliest round, then
  the cell recorded first), NaN outside R: apply u_C for j steps, then ask again. Where
  every j is 1 (the default in 2-D) it is a memoryless state feedback and R is invariant;
  with holds, R is reached again at every decision and the states between are proved safe.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.linalg

from ..problem.systems import System
from .grow import grid_edges


def lqr(system: System, q: float = 1.0, r: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the discrete LQR of the linearisation, cost sum q |x_k|^2 + r |u_k|^2:
    P the stabilising solution of the Riccati equation, K = -(r I + B^T P B)^-1 B^T P A, so
    that A + B K is Schur ((A, B) is stabilisable: `System` checks it)."""
    A, B = system.A, system.B
    m = B.shape[1]
    P = scipy.linalg.solve_discrete_are(A, B, q * np.eye(system.n), r * np.eye(m))
    K = -np.linalg.solve(r * np.eye(m) + B.T @ P @ B, B.T @ P @ A)
    return K, P


def candidates(system: System, per_axis: int = 5) -> np.ndarray:
    """The controls a grown cell tries, in order: `per_axis` equally spaced values of each
    input over U (its bounds among them), every combination, the smallest first (by the
    largest share of its bound any input uses; ties in the order of the grid)."""
    lo, hi = system.U
    axes = [np.linspace(a, b, per_axis) for a, b in zip(lo, hi)]
    grid = np.array(list(itertools.product(*axes)), float).reshape(-1, len(lo))
    share = np.max(np.where(grid < 0, grid / lo, grid / hi), 1)
    return grid[np.argsort(share, kind="stable")]


@dataclass(frozen=True)
class Controller:
    """The certificate's feedback kappa (module docstring) as a function of (N, n) states,
    returning (N, m) controls, NaN outside the certified region (`plan`: with the steps each
    is held). `Controller.load(path)` reads a certificate (through the checker's reader:
    nothing it names is run)."""

    K: np.ndarray
    P: np.ndarray
    c2: float
    lo: np.ndarray           # the growth's grid over X
    hi: np.ndarray
    shape: tuple
    index: np.ndarray        # the grown cells: flat index on shape * 2^splits
    rounds: np.ndarray
    splits: np.ndarray
    control: np.ndarray      # each cell's control, an index into `controls` (-1: none, a core cell)
    steps: np.ndarray        # each cell's hold j (0: a core cell)
    controls: np.ndarray

    @classmethod
    def load(cls, path, model=None, given=None) -> "Controller":
        """The feedback of the controlled certificate at `path`, its files checked as `check`
        reads them (hashes, limits; not its obligations: `safedoa check` proves those);
        `model` and `given` as for `check.reader.read_certificate`."""
        from ..check import cell_arrays, read_certificate

        cert = read_certificate(path, given, model)
        claim = cert.claim
        if claim.K is None:
            raise ValueError(f"{path} is not a certificate of a system with inputs: it has no feedback")
        n, m = claim.K.shape[1], claim.K.shape[0]
        g, empty = claim.growth, np.zeros(0, np.int64)
        if g is None:
            return cls(claim.K, claim.P, claim.c2_quadratic, np.zeros(n), np.ones(n), (1,) * n, empty, empty, empty,
                       empty, empty, np.zeros((0, m)))
        arrays = cert.arrays()
        cols, why = cell_arrays(g, arrays)
        if why:
            raise ValueError(f"{path}: {why}")
        index, rounds, steps, splits = cols
        control = np.asarray(arrays.get("cells_control", np.full(len(index), -1)), np.int64)
        return cls(claim.K, claim.P, claim.c2_quadratic, g.lo, g.hi, g.shape, index, rounds, splits, control,
                   steps, np.asarray(g.controls, float).reshape(-1, m))

    @cached_property
    def tables(self) -> list:
        """Per split level s of the grown cells: (its shape, its edges, each cell's key
        round * (cells + 1) + its position among the recorded cells on that grid, -1 where
        no grown cell is)."""
        out, N = [], len(self.index) + 1
        grown = self.rounds > 0
        for s in np.unique(self.splits[grown]) if len(self.index) else ():
            sel = np.nonzero(grown & (self.splits == s))[0]
            shape = tuple(int(k) << int(s) for k in self.shape)
            key = np.full(int(np.prod(shape)), -1, np.int64)
            key[self.index[sel]] = self.rounds[sel].astype(np.int64) * N + sel
            out.append((shape, [grid_edges(a, b, k) for a, b, k in zip(self.lo, self.hi, shape)], key))
        return out

    def plan(self, x) -> tuple[np.ndarray, np.ndarray]:
        """kappa at the states x (N, n): the controls (N, m) and how many steps each is held
        (N,): K x for 1 step in the core, u_C for its cell's j steps in a grown cell (the
        earliest round, then the cell recorded first, where cells share a face); NaN and 0
        outside R."""
        x = np.atleast_2d(np.asarray(x, float))
        n, m = self.K.shape[1], self.K.shape[0]
        if x.ndim != 2 or x.shape[1] != n:
            raise ValueError(f"the controller takes states of shape (N, {n}), got {np.shape(x)}")
        out, hold = np.full((len(x), m), np.nan), np.zeros(len(x), np.int64)
        core = np.einsum("bi,ij,bj->b", x, self.P, x) <= self.c2
        out[core], hold[core] = x[core] @ self.K.T, 1
        p = np.nonzero(np.all((x >= self.lo) & (x <= self.hi), 1) & ~core)[0]
        none = np.iinfo(np.int64).max
        best = np.full(len(p), none)
        for shape, edges, key in self.tables:
            # a point on a shared face lies in the cells on both sides: each axis's two candidates
            sides = [[np.clip(np.searchsorted(e, x[p, d], side) - 1, 0, len(e) - 2) for side in ("left", "right")]
                     for d, e in enumerate(edges)]
            for combo in itertools.product((0, 1), repeat=n):
                k = key[np.ravel_multi_index(tuple(sides[d][c] for d, c in enumerate(combo)), shape)]
                best = np.where(k >= 0, np.minimum(best, np.where(k >= 0, k, none)), best)
        found = best < none
        cell = best[found] % (len(self.index) + 1)
        out[p[found]], hold[p[found]] = self.controls[self.control[cell]], self.steps[cell]
        return out, hold

    def __call__(self, x) -> np.ndarray:
        """The controls of `plan` (N, m), NaN outside R."""
        return self.plan(x)[0]


def closed_loop(system: System, kappa, x, steps: int = 2000, tol: float = 1e-3, record: bool = False) -> dict:
    """The closed loop of the feedback `kappa` from the states x (N, n), in plain float64,
    for `steps` steps: at a decision, kappa.plan(x) gives a control and its hold j (a
    `Controller`; a plain callable: j = 1), applied for j steps, then kappa decides again.
    Returns {"points", "outside R" (a decision where kappa is NaN), "control outside U",
    "unsafe" (g >= 1 or outside X at a step), "not home" (|x| >= tol at the end),
    "failures" (points with any of these), "final" (the largest |x| at the end)}: what a
    sound certificate with its own feedback gives as 0 failures; with `record`, also
    "states", the trajectories (steps + 1, N, n), NaN after a decision outside R."""
    import torch

    x = np.atleast_2d(np.asarray(x, float))
    lo, hi = system.U
    plan = getattr(kappa, "plan", lambda y: (kappa(y), np.ones(len(y), np.int64)))
    bad = {k: np.zeros(len(x), bool) for k in ("outside R", "control outside U", "unsafe")}
    u, left = np.zeros((len(x), len(lo))), np.zeros(len(x), np.int64)
    states = [x] if record else None
    with torch.no_grad():
        for _ in range(steps):
            due = np.nonzero(left <= 0)[0]
            if len(due):
                u[due], left[due] = plan(x[due])
                nan = np.isnan(u[due]).any(1)
                bad["outside R"][due] |= nan
                bad["control outside U"][due] |= ~nan & ~np.all((u[due] >= lo) & (u[due] <= hi), 1)
                left[due[nan]] = 1  # asked again at the next step
            t = torch.from_numpy(x)
            bad["unsafe"] |= (system.g_torch(t).numpy() >= 1) | ~system.in_box(t).numpy()
            x = system.f_input_torch(t, torch.from_numpy(np.nan_to_num(u))).numpy()
            left -= 1
            if record:  # a trajectory ends at its first decision outside R
                states.append(np.where(bad["outside R"][:, None], np.nan, x))
    norm = np.linalg.norm(x, axis=1)
    home = norm < tol
    out = {"points": len(x)} | {k: int(v.sum()) for k, v in bad.items()} | {"not home": int((~home).sum())}
    out |= {"failures": int((bad["outside R"] | bad["control outside U"] | bad["unsafe"] | ~home).sum()),
            "final": float(norm.max(initial=0.0))}
    return out | ({"states": np.stack(states)} if record else {})
