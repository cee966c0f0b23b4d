"""Value functions V and W of the safe DOA, and the ground truth they give (Sections V to VII).

For the system x+ = f(x) with safe set S = {g < 1}:

    gamma(x) = 1 + 1 / ReLU(1 - g(x))          (infinite outside S; Remark on the transformation)
    alpha(x) = mu * scale * |x|^2              (paper: scale = dt, mu = 1)
    V(x)     = sum_k gamma(x_k) alpha(x_k)     along x_{k+1} = f(x_k), x_0 = x   (eq. Lyapunov1)
    W(x)     = 1 - exp(-V(x))                                                     (eq. Lyapunov2)
    xi(x)    = 1 - exp(-gamma(x) alpha(x)),    beta(x) = exp(gamma(x) alpha(x)) - 1

The characterisation theorem: the safe DOA is {V < inf} = {W < 1}. V solves the Lyapunov
equation V(x) = gamma(x) alpha(x) + V(f(x)); W solves Zubov's equation (1)
W(x) - W(f(x)) = xi(x) (1 - W(f(x))) everywhere and, on S, (2)
W(x) - W(f(x)) = beta(x) (1 - W(x)). W is the unique bounded solution of (1) that is
continuous at 0 with W(0) = 0 (Section VII), so the fixed-point iteration
w <- xi + (1 - xi) w(f(.)) converges to it.

`mu` is the scaling of Section IX (V_hat = mu V, i.e. alpha replaced by mu alpha).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg
import torch
from tqdm import tqdm

from ..problem.systems import InvalidSystem, System

# Outcome codes of a simulated trajectory.
CONVERGED, UNSAFE, DIVERGED, STALLED, UNDECIDED, CAPPED = 1, 2, 3, 4, 5, 6
OUTCOMES = {CONVERGED: "converged", UNSAFE: "left the safe set", DIVERGED: "diverged",
            STALLED: "settled away from the origin", UNDECIDED: "undecided after max_steps",
            CAPPED: "sum above the cap"}


def lyapunov_matrix(A: np.ndarray, Q: np.ndarray | None = None) -> np.ndarray:
    """P solving the discrete Lyapunov equation A^T P A - P = -Q (Q = I by default)."""
    Q = np.eye(A.shape[0]) if Q is None else Q
    P = scipy.linalg.solve_discrete_lyapunov(A.T, Q)
    return (P + P.T) / 2


@dataclass(frozen=True)
class Simulation:
    """Trajectories from a batch of initial states, summarised.

    V: the truncated sum of gamma * alpha (inf when the trajectory leaves S, diverges, is
    undecided or its sum passed the simulation's cap). W = 1 - exp(-V). outcome: one of the
    codes in `OUTCOMES`. steps: the step at which the outcome was decided. tail: an
    estimate, with a factor 2 of margin, of the neglected tail sum_{k >= steps} gamma alpha
    (x_k) for converged points, from the linearisation (sum_k |A^k x|^2 = x^T P x); 0
    elsewhere.
    """

    V: torch.Tensor
    outcome: torch.Tensor
    steps: torch.Tensor
    tail: torch.Tensor

    @property
    def W(self) -> torch.Tensor:
        return -torch.expm1(-self.V)

    @property
    def in_doa(self) -> torch.Tensor:
        return self.outcome == CONVERGED

    def counts(self) -> dict:
        return outcome_counts(self.outcome)


def outcome_counts(outcome) -> dict:
    """{outcome name: trajectories} (outcome: a tensor or array of codes); CAPPED only where
    a cap stopped some."""
    counts = {name: int((outcome == code).sum()) for code, name in OUTCOMES.items()}
    return {name: k for name, k in counts.items() if k or name != OUTCOMES[CAPPED]}


@dataclass(frozen=True)
class ValueFunctions:
    """gamma, alpha, xi, beta, V and W for one system.

    Args:
        system: the system.
        alpha_scale: alpha(x) = mu * alpha_scale * |x|^2; default the system's dt (1 if none).
        mu: the scaling of Section IX (40 / C_max in training); 1 for the paper's V and W.
        converge_radius: a trajectory with |x_k| <= this has converged (tail estimated).
        diverge_radius: a trajectory with |x_k|_inf > this has diverged (C_X of Section IX);
            default 1000 times the largest |bound| of the box.
        stall_step: a trajectory whose step |x_{k+1} - x_k|_inf falls below this while
            |x_k| > 1000 * converge_radius has settled at another equilibrium (outside).
        max_steps: trajectories still undecided after this many steps count as outside.
    """

    system: System
    alpha_scale: float | None = None
    mu: float = 1.0
    converge_radius: float = 1e-6
    diverge_radius: float | None = None
    stall_step: float = 1e-10
    max_steps: int = 20000
    P: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if self.alpha_scale is not None and not self.alpha_scale > 0:
            raise ValueError(f"alpha_scale must be positive, got {self.alpha_scale}")
        if not self.mu > 0:
            raise ValueError(f"mu must be positive, got {self.mu}")
        object.__setattr__(self, "P", lyapunov_matrix(self.system.A))

    @property
    def scale(self) -> float:
        """The coefficient a in alpha(x) = a |x|^2 (mu included)."""
        base = self.alpha_scale if self.alpha_scale is not None else (self.system.dt or 1.0)
        return self.mu * base

    @property
    def c_x(self) -> float:
        if self.diverge_radius is not None:
            return self.diverge_radius
        return 1000.0 * float(np.max(np.abs(self.system.domain)))

    def gamma(self, x: torch.Tensor) -> torch.Tensor:
        return 1 + 1 / torch.clamp(1 - self.system.g_torch(x), min=0)

    def alpha(self, x: torch.Tensor) -> torch.Tensor:
        return self.scale * (x * x).sum(dim=1)

    def gamma_alpha(self, x: torch.Tensor) -> torch.Tensor:
        """gamma(x) alpha(x), with the convention inf * 0 = 0 at the origin."""
        a = self.alpha(x)
        return torch.where(a == 0, torch.zeros_like(a), self.gamma(x) * a)

    def xi(self, x: torch.Tensor) -> torch.Tensor:
        return -torch.expm1(-self.gamma_alpha(x))

    def beta(self, x: torch.Tensor) -> torch.Tensor:
        return torch.expm1(self.gamma_alpha(x))

    def simulate(self, x: torch.Tensor, cap: float = float("inf"), step=None) -> Simulation:
        """Simulate every row of x (batch, n) until it converges, leaves S or diverges, or,
        for a caller to whom every V above `cap` is the same (the training targets, 1 above
        C_max), until its running sum passes `cap`: the sum only grows (gamma alpha >= 0),
        so V > cap then, and the trajectory stops (outcome CAPPED, V = inf) at the next step
        that is a multiple of 16 (fewer steps with bookkeeping; an outcome decided before that
        step stands: any V > cap is the same to the caller). Each row is simulated on its
        own: the others' outcomes change none of its values. `step` (a function of the
        running states, default f) gives the next states: an adversary's f(x, theta(x)) for a
        system with disturbances (`robust.adversarial_values`); one that draws random numbers
        (random switching) draws them for the rows still running, so there a row's values do
        depend on the others."""
        self.system.check_batch(x)
        step = step or self.system.f_torch
        if not torch.isfinite(x).all():
            raise ValueError("initial states must be finite")
        batch = x.shape[0]
        V = torch.zeros(batch, dtype=x.dtype, device=x.device)
        outcome = torch.zeros(batch, dtype=torch.int8, device=x.device)
        steps = torch.zeros(batch, dtype=torch.int64, device=x.device)
        tail = torch.zeros(batch, dtype=x.dtype, device=x.device)
        P = torch.as_tensor(self.P, dtype=x.dtype, device=x.device)
        idx = torch.arange(batch, device=x.device)
        cur = x.clone()
        r2 = self.converge_radius**2

        # points already at the origin's doorstep
        done = (cur * cur).sum(1) <= r2
        self._settle(cur, idx, done, V, outcome, steps, tail, 0, P)
        idx, cur = idx[~done], cur[~done]
        Vc = V[idx]  # the sums of the trajectories still running, in the order of idx
        for k in range(self.max_steps):
            if idx.numel() == 0:
                break
            ga = self.gamma_alpha(cur)
            unsafe = ~torch.isfinite(ga)
            Vc = Vc + ga
            nxt = step(cur)
            bad = ~torch.isfinite(nxt).all(1) & ~unsafe
            if bad.any():
                p = cur[bad][0].tolist()
                raise InvalidSystem(
                    f"system {self.system.name!r}: f is not finite at x = {p} (f(x) = "
                    f"{self.system.evaluate_point(p).tolist()})"
                )
            diverged = ~unsafe & (nxt.abs().amax(1) > self.c_x)
            norm2 = (nxt * nxt).sum(1)
            converged = ~unsafe & ~diverged & (norm2 <= r2)
            stalled = (~unsafe & ~diverged & (norm2 > 1e6 * r2)
                       & ((nxt - cur).abs().amax(1) < self.stall_step))
            out = unsafe | diverged | stalled
            if cap < float("inf") and k % 16 == 15:  # every 16 steps: fewer steps with bookkeeping
                capped = (Vc > cap) & ~(out | converged)
                outcome[idx[capped]] = CAPPED
                out = out | capped
            if not (out | converged).any():  # nothing decided at this step: no bookkeeping
                cur = nxt
                continue
            outcome[idx[unsafe]] = UNSAFE
            outcome[idx[diverged]] = DIVERGED
            outcome[idx[stalled]] = STALLED
            V[idx[converged]] = Vc[converged]
            V[idx[out]] = torch.inf
            steps[idx[out]] = k
            self._settle(nxt, idx, converged, V, outcome, steps, tail, k + 1, P)
            keep = ~(out | converged)
            idx, cur, Vc = idx[keep], nxt[keep], Vc[keep]
        outcome[idx] = UNDECIDED
        V[idx] = torch.inf
        steps[idx] = self.max_steps
        return Simulation(V=V, outcome=outcome, steps=steps, tail=tail)

    def _settle(self, x, idx, mask, V, outcome, steps, tail, k, P):
        """Mark idx[mask] converged at step k, with the tail estimate 2 gamma a x^T P x."""
        if not mask.any():
            return
        xs = x[mask]
        quad = ((xs @ P) * xs).sum(1)
        tail[idx[mask]] = 2 * self.gamma(xs) * self.scale * quad
        outcome[idx[mask]] = CONVERGED
        steps[idx[mask]] = k

    def V(self, x: torch.Tensor) -> torch.Tensor:
        return self.simulate(x).V

    def W(self, x: torch.Tensor) -> torch.Tensor:
        return self.simulate(x).W


# ---- ground truth on a grid ------------------------------------------------------------

def grid_axes(system: System, grid: int) -> list[np.ndarray]:
    """`grid` equally spaced points per axis over X, end points included."""
    if int(grid) != grid or grid < 2:
        raise ValueError(f"grid must be an integer >= 2 (points per axis), got {grid}")
    return [np.linspace(lo, hi, int(grid)) for lo, hi in system.domain]


def grid_points(axes: list[np.ndarray]) -> np.ndarray:
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


MAX_GRID_POINTS = 50_000_000


@dataclass(frozen=True)
class GridDOA:
    """The safe DOA sampled on a grid over X: membership, V, and the area it gives.

    area = (number of grid points in the safe DOA) * (volume of one grid cell), the Riemann
    sum with spacing h_i = (hi_i - lo_i) / (grid - 1); fraction = area / volume(X). (Counting
    the share of the grid^n points instead would bias a set inside X low by about 2n / grid.)
    """

    system: str
    grid: int
    axes: list
    inside: np.ndarray  # bool, shape (grid,) * n
    V: np.ndarray  # float, shape (grid,) * n, inf outside
    counts: dict
    volume: float

    @property
    def cell_volume(self) -> float:
        return float(np.prod([a[1] - a[0] for a in self.axes]))

    @property
    def area(self) -> float:
        return float(self.inside.sum()) * self.cell_volume

    @property
    def fraction(self) -> float:
        return self.area / self.volume

    @property
    def W(self) -> np.ndarray:
        return -np.expm1(-self.V)

    def summary(self) -> dict:
        return {"system": self.system, "grid": self.grid, "area": self.area,
                "fraction": self.fraction, "volume_X": self.volume, "outcomes": self.counts}


def safe_doa_grid(values: ValueFunctions, grid: int, chunk: int = 200_000,
                  progress: bool = False) -> GridDOA:
    """Simulate every point of a grid x grid x ... grid over X (float64, CPU)."""
    system = values.system
    axes = grid_axes(system, grid)
    total = int(grid) ** system.n
    if total > MAX_GRID_POINTS:
        raise ValueError(
            f"a grid of {grid} points per axis in {system.n}-D has {total} points, more than "
            f"{MAX_GRID_POINTS}; use a smaller grid"
        )
    pts = grid_points(axes)
    V = np.empty(total)
    outcome = np.empty(total, dtype=np.int8)
    starts = range(0, total, chunk)
    for s in tqdm(starts, desc=f"safe DOA {system.name}", disable=not progress, unit="chunk"):
        sim = values.simulate(torch.from_numpy(pts[s:s + chunk]))
        V[s:s + chunk] = sim.V.numpy()
        outcome[s:s + chunk] = sim.outcome.numpy()
    shape = (int(grid),) * system.n
    counts = outcome_counts(outcome)
    return GridDOA(system=system.name, grid=int(grid), axes=axes,
                   inside=(outcome == CONVERGED).reshape(shape), V=V.reshape(shape),
                   counts=counts, volume=system.volume)


def cache_path(system: System, what: str, folder) -> Path:
    """Where `folder` keeps something simulated for `system`: SYSTEM-WHAT-HASH.npz, HASH of the
    system's definition and the library's code (so that a change of either simulates again)."""
    import hashlib
    import json

    from ..base.fileio import code_version

    definition = json.dumps([system.name, [str(e) for e in system.f], [str(e) for e in system.g],
                             system.domain, code_version()])
    return Path(folder) / f"{system.name}-{what}-{hashlib.sha256(definition.encode()).hexdigest()[:12]}.npz"


def cached_safe_doa(system: System, grid: int, folder, progress: bool = False) -> GridDOA:
    """`safe_doa_grid(ValueFunctions(system), grid)`, kept in `folder` as
    SYSTEM-doa-GRID-HASH.npz (`cache_path`) and read back from there: the chapters of the
    book count areas and draw the true safe DOA on the same grid several times."""
    import json

    def compute():
        doa = safe_doa_grid(ValueFunctions(system), grid, progress=progress)
        return {"axes": np.array(doa.axes), "inside": doa.inside, "V": doa.V, "counts": json.dumps(doa.counts)}

    from ..base.fileio import cached_arrays

    z = cached_arrays(cache_path(system, f"doa-{int(grid)}", folder), ("axes", "inside", "V", "counts"), compute)
    return GridDOA(system=system.name, grid=int(grid), axes=list(z["axes"]), inside=z["inside"], V=z["V"],
                   counts=json.loads(str(z["counts"])), volume=system.volume)


@dataclass(frozen=True)
class ValueIteration:
    """Result of the fixed-point iteration of Zubov's equation (1) on a grid."""

    axes: list
    W: np.ndarray  # shape (grid,) * n
    iterations: int
    converged: bool
    changes: list  # sup-norm change per iteration


def interpolation_matrix(axes: list[np.ndarray], y: np.ndarray) -> tuple["scipy.sparse.csr_matrix", np.ndarray]:
    """Sparse M with (M w)[i] = multilinear interpolation of grid values w at y[i].

    Rows whose point lies outside the grid box are zero; the second output marks them.
    """
    import scipy.sparse  # here: the certificate commands, which need lyapunov_matrix only, do not import it

    n = len(axes)
    lo = np.array([a[0] for a in axes])
    h = np.array([a[1] - a[0] for a in axes])
    N = np.array([len(a) for a in axes])
    outside = np.any((y < lo - 1e-12) | (y > np.array([a[-1] for a in axes]) + 1e-12), axis=1)
    s = (y - lo) / h
    i0 = np.clip(np.floor(s).astype(np.int64), 0, N - 2)
    t = np.clip(s - i0, 0.0, 1.0)
    strides = np.array([int(np.prod(N[d + 1:])) for d in range(n)])
    rows, cols, vals = [], [], []
    inside_rows = np.nonzero(~outside)[0]
    for corner in range(2**n):
        bits = np.array([(corner >> d) & 1 for d in range(n)])
        w = np.prod(np.where(bits, t, 1 - t), axis=1)
        col = ((i0 + bits) * strides).sum(1)
        rows.append(inside_rows)
        cols.append(col[inside_rows])
        vals.append(w[inside_rows])
    M = scipy.sparse.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(len(y), int(np.prod(N)))
    )
    return M, outside


def _operator(values: ValueFunctions, axes: list, y: np.ndarray):
    """(M, const) with M w + const the grid values w at the images y, interpolated, under
    the two boundary conditions of `value_iteration`."""
    M, outside = interpolation_matrix(axes, np.nan_to_num(y, nan=np.inf, posinf=np.inf, neginf=-np.inf))
    r0 = 2 * max(a[1] - a[0] for a in axes)
    near = ~outside & (np.linalg.norm(y, axis=1) <= r0)
    gamma0 = float(values.gamma(torch.zeros(1, values.system.n, dtype=torch.float64))[0])
    local = -np.expm1(-gamma0 * values.scale * np.einsum("bi,ij,bj->b", y[near], values.P, y[near]))
    M = M.tolil()
    M[np.nonzero(near)[0]] = 0
    M = M.tocsr()
    const = np.zeros(len(y))
    const[outside] = 1.0
    const[near] = local
    return M, const


def value_iteration(values: ValueFunctions, grid: int, w0: float | np.ndarray = 0.0,
                    tol: float = 1e-9, max_iter: int = 20000, progress: bool = False,
                    images=None) -> ValueIteration:
    """Iterate w <- xi + (1 - xi) w(f(.)) on a grid over X until the sup-norm change < tol.

    w(f(x)) is interpolated multilinearly. Two boundary conditions make the fixed point
    the paper's W: outside X, w = 1 (a trajectory leaving X counts as leaving the domain;
    exact when the safe DOA is invariant inside X, as for the Van der Pol example); within
    two grid cells of the origin, w is the local solution 1 - exp(-gamma(0) a x^T P x), which
    is what continuity at 0 with W(0) = 0 (the uniqueness theorem of Section VIII) selects.

    `images`: a function of the grid points (N, n) returning a list of arrays of images,
    for a map with disturbances f(x, theta_k) at each theta_k of a grid; the iteration is
    then w <- xi + (1 - xi) max_k w(f(., theta_k)), the robust Zubov equation
    (`safedoa.truth.robust.robust_value_iteration`).
    """
    system = values.system
    axes = grid_axes(system, grid)
    x = grid_points(axes)
    xt = torch.from_numpy(x)
    xi = values.xi(xt).numpy()
    ops = [_operator(values, axes, y) for y in (images(xt) if images else [system.f_torch(xt).numpy()])]
    M, const = ops[0]
    w = np.broadcast_to(np.asarray(w0, dtype=float), (len(x),)).astype(float).copy() \
        if np.ndim(w0) == 0 else np.asarray(w0, dtype=float).ravel().copy()
    changes = []
    converged = False
    bar = tqdm(range(max_iter), desc="value iteration", disable=not progress)
    for _ in bar:
        new = xi + (1 - xi) * (M @ w + const if len(ops) == 1 else np.max([M @ w + c for M, c in ops], axis=0))
        change = float(np.max(np.abs(new - w)))
        changes.append(change)
        w = new
        if change < tol:
            converged = True
            break
    bar.close()
    shape = (int(grid),) * system.n
    return ValueIteration(axes=axes, W=w.reshape(shape), iterations=len(changes),
                          converged=converged, changes=changes)
