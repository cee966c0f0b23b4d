"""A reference estimate of the safe null-controllability region (ours, beyond the paper; the
book's chapter 11, the controlled case).

For x+ = f(x, u), u in the box U, the safe null-controllability region is

    N = { x0 : some sequence u_0, u_1, ... in U keeps every x_k in S and x_k -> 0 }.

Its value function V(x) = alpha(x) + inf_u V(f(x, u)) (infinite outside S) is the paper's
(Section V) with an infimum over the input in place of the single successor, and N = {V < inf}.
`reference_region` estimates N on a grid by backward reachability: the grid points in S
within one grid spacing of the origin (the target, where the linearisation's feedback takes
over), then, round after round, a grid point in S joins when, for one control u of a fine
grid over U, its successor lies in X and its nearest grid point has joined. The successor is
the state after u is held until it has moved at least one grid spacing along some axis (at
most `hold` steps, every state on the way in S and X): a finely sampled system moves less
than half a spacing in one step where it is slow, and a one-step successor rounded back onto
its own point would never join (measured, pendulum_actuator on 61 points per axis: one-step
successors give an area of 6.08 where the certificate proves 9.75). Nearest points
make it an estimate, not a proof (a successor rounded onto a joined point may lie just
outside N); it is labelled so wherever it is shown, and the certified region is measured
against it. Known answers check it: x+ = a x + u, |u| <= 1, a > 1 has N = (-1/(a-1), 1/(a-1)).
"""
from __future__ import annotations

import itertools

import numpy as np
import sympy as sp
import torch

from ..problem.systems import System
from .values import GridDOA, grid_axes, grid_points


def control_grid(system: System, per_axis: int = 21) -> np.ndarray:
    """`per_axis` equally spaced values of each input over U (its bounds and, for an odd count
    on a symmetric U, 0 among them), every combination: (per_axis^m, m)."""
    lo, hi = system.U
    axes = [np.linspace(a, b, per_axis) for a, b in zip(lo, hi)]
    return np.array(list(itertools.product(*axes)), float).reshape(-1, len(lo))


def reference_region(system: System, grid: int, per_axis: int | None = None, rounds: int = 100_000,
                     hold: int = 64) -> GridDOA:
    """N on a grid of `grid` points per axis over X (the module docstring), with `per_axis`
    controls per input (default: enough that one control step moves the linearised successor
    by at most one grid spacing, |B_i| du <= h, from 21 to 201), each held for at most `hold`
    steps; `V` holds each joined point's round (its holds to the target), inf elsewhere.
    Bounded by counts: stops at the fixed point or after `rounds` rounds."""
    if not system.inputs:
        raise ValueError(f"system {system.name!r} has no inputs: its safe DOA is `values.safe_doa_grid`'s")
    axes = grid_axes(system, grid)
    x = grid_points(axes)
    n, h = system.n, np.array([a[1] - a[0] for a in axes])
    if per_axis is None:
        lo, hi = system.U
        moves = np.max(np.abs(system.B) / h[:, None], 0) * (hi - lo)  # grid spacings per input's whole range
        per_axis = int(np.clip(np.ceil(moves.max()) + 1, 21, 201)) | 1  # odd: 0 among them on a symmetric U
    with torch.no_grad():
        safe = system.g_torch(torch.from_numpy(x)).numpy() < 1
    controls = control_grid(system, per_axis)
    succ = np.empty((len(controls), len(x)), np.int64)
    with torch.no_grad():
        for k, u in enumerate(controls):
            y, inside = _held(system.at_input(u), x, h, hold)
            i = np.clip(np.rint((y - system.lo) / h).astype(np.int64), 0, grid - 1)
            flat = np.ravel_multi_index(tuple(i.T), (grid,) * n)
            succ[k] = np.where(inside, flat, -1)
    steps = np.full(len(x), np.inf)
    joined = safe & np.all(np.abs(x) <= h * (1 + 1e-9), 1)
    steps[joined] = 0
    for r in range(1, rounds + 1):
        reach = np.zeros(len(x), bool)
        for k in range(len(controls)):
            s = succ[k]
            reach |= (s >= 0) & joined[np.maximum(s, 0)]
        new = reach & safe & ~joined
        if not new.any():
            break
        joined |= new
        steps[new] = r
    shape = (int(grid),) * n
    counts = {"joined": int(joined.sum()), "unsafe": int((~safe).sum()), "rounds": int(np.max(steps[joined]))}
    return GridDOA(system=system.name, grid=int(grid), axes=axes, inside=joined.reshape(shape),
                   V=steps.reshape(shape), counts=counts, volume=system.volume)


def _held(system: System, x: np.ndarray, h: np.ndarray, hold: int) -> tuple[np.ndarray, np.ndarray]:
    """The successors of the points x under `system` (one control, held): f^j(x) for the
    first j <= `hold` at which the state has moved at least one spacing h along some axis,
    and whether every state on the way (f^1 .. f^j) is finite, in X and, before the last, in S."""
    y, ok = x.copy(), np.ones(len(x), bool)
    go = np.arange(len(x))
    lo, hi = system.lo, system.hi
    for _ in range(hold):
        z = system.f_torch(torch.from_numpy(y[go])).numpy()
        y[go] = z
        inX = np.all((z >= lo) & (z <= hi) & np.isfinite(z), 1)
        ok[go] &= inX
        moved = np.any(np.abs(z - x[go]) >= h, 1)
        more = ok[go] & ~moved
        if more.any():  # a state on the way stays only if it is safe
            ok[go[more]] &= system.g_torch(torch.from_numpy(z[more])).numpy() < 1
        go = go[ok[go] & ~moved]
        if not go.size:
            break
    return y, ok


def null_controllable_polygon(system: System, rounds: int = 20_000, tol: float = 1e-12) -> tuple[np.ndarray, int]:
    """The exact safe null-controllability region of a linear 2-D system x+ = A x + B u, u in
    the box U, safe set the box X (no obstacle), by polytope iteration (Gutman and Cwikel's
    null-controllable sets of constrained linear systems): C_0 = {0} and

        C_k = X ∩ A^-1 (C_{k-1} ⊕ (-B U)),

    the states brought to 0 in k steps inside X; C_{k-1} ⊂ C_k (0 is held with u = 0), and,
    (A, B) controllable with 0 inside U and X, N is their union (a trajectory that converges
    enters the neighbourhood of 0 that is null-controllable in 2 steps). Each C_k is a
    convex polygon: its vertices are the hull of the sums of C_{k-1}'s vertices and -B U's,
    mapped by A^-1 and clipped to X. Stops when the area grows by at most `tol` (relative)
    or after `rounds` rounds. Returns (the vertices of the last C_k, counter-clockwise; k).
    Floating point, not outward rounded: a known answer to measure estimates against."""
    if system.n != 2 or not system.inputs or system.g:
        raise ValueError(f"polytope iteration is for 2 states with inputs and no obstacle; {system.name} has "
                         f"{system.n} states, {len(system.inputs)} inputs, {len(system.g)} obstacles")
    variables = list(system.states) + list(system.u)
    for e in system.f:
        try:
            linear = sp.Poly(e, *variables).total_degree() <= 1
        except sp.PolynomialError:
            linear = False
        if not linear:
            raise ValueError(f"polytope iteration needs f linear in x and u; {system.name} has {e}")
    A, B = system.A, system.B
    if abs(np.linalg.det(A)) < 1e-12:
        raise ValueError(f"polytope iteration maps by A^-1; {system.name}'s A is singular")
    lo, hi = system.U
    corners = np.array(list(itertools.product(*zip(lo, hi))), float)
    W, Ainv = -(corners @ B.T), np.linalg.inv(A)
    V, area = np.zeros((1, 2)), 0.0
    for k in range(1, rounds + 1):
        V = _clip(_hull(((V[:, None, :] + W[None, :, :]).reshape(-1, 2)) @ Ainv.T), system.lo, system.hi)
        new = _area(V)
        if k > 2 and new - area <= tol * new:
            return V, k
        area = new
    return V, rounds


def in_polygon(V: np.ndarray, x: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Which points x (N, 2) lie in the convex polygon of counter-clockwise vertices V
    (within `tol` of its edges)?"""
    e = np.roll(V, -1, 0) - V
    cross = e[None, :, 0] * (x[:, None, 1] - V[None, :, 1]) - e[None, :, 1] * (x[:, None, 0] - V[None, :, 0])
    return np.all(cross >= -tol * np.linalg.norm(e, axis=1)[None, :], 1)


def _hull(p: np.ndarray) -> np.ndarray:
    """The convex hull of points p (k, 2), counter-clockwise, no collinear vertex (Andrew's
    monotone chain; a segment or a point where p is degenerate)."""
    p = np.unique(p, axis=0)
    if len(p) <= 2:
        return p
    if len(p) > 64:  # Qhull, where the points span the plane
        from scipy.spatial import ConvexHull, QhullError

        try:
            return p[ConvexHull(p).vertices]  # counter-clockwise in 2-D
        except QhullError:
            pass

    def chain(points):
        out = []
        for q in points:
            while len(out) >= 2 and _turn(out[-2], out[-1], q) <= 1e-15 * (1 + np.abs(q).max()):
                out.pop()
            out.append(q)
        return out

    lower, upper = chain(p), chain(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _turn(o, a, b) -> float:
    """The cross product (a - o) x (b - o): positive for a counter-clockwise turn."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _clip(V: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The convex polygon V clipped to the box [lo, hi] (Sutherland and Hodgman, one
    half-plane a_d x_d <= b at a time)."""
    for d in range(2):
        for sign, bound in ((1.0, hi[d]), (-1.0, -lo[d])):
            if len(V) == 0:
                return V
            out, n = [], len(V)
            for i in range(n):
                p, q = V[i], V[(i + 1) % n]
                sp_, sq = sign * p[d] - bound, sign * q[d] - bound
                if sp_ <= 0:
                    out.append(p)
                if (sp_ < 0 < sq) or (sq < 0 < sp_):
                    out.append(p + (q - p) * (sp_ / (sp_ - sq)))
            V = np.array(out).reshape(-1, 2)
    return _hull(V) if len(V) > 2 else V


def _area(V: np.ndarray) -> float:
    if len(V) < 3:
        return 0.0
    x, y = V[:, 0], V[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
