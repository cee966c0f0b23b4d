"""A reference estimate of the safe null-controllability region (ours, beyond the paper; the
book's chapter 11, the controlled case).

For x+ = f(x, u), u in the box U, the safe null-controllability region is

    N = { x0 : some sequence u_0, u_1, ... in U keeps every x_k in S and x_k -> 0 }.

Its value function V(x) = alpha(x) + inf_u V(f(x, u)) (infinite outside S) is the paper's
(Section V) with an infimum over the input in place of the single successor, and N = {V < inf}.
`reference_region` estimates N on a grid by backward reachability: the grid points in S
within one grid spacing of the origin (the target, where the linearisation's feedback takes
over), then, round after round, a grid point in S joins when, for one control of a fine grid
over U, its successor f(x, u) lies in X and its nearest grid point has joined. Nearest points
make it an estimate, not a proof (a successor rounded onto a joined point may lie just
outside N); it is labelled so wherever it is shown, and the certified region is measured
against it. Known answers check it: x+ = a x + u, |u| <= 1, a > 1 has N = (-1/(a-1), 1/(a-1)).
"""
from __future__ import annotations

import itertools

import numpy as np
import torch

from ..problem.systems import System
from .values import GridDOA, grid_axes, grid_points


def control_grid(system: System, per_axis: int = 21) -> np.ndarray:
    """`per_axis` equally spaced values of each input over U (its bounds and, for an odd count
    on a symmetric U, 0 among them), every combination: (per_axis^m, m)."""
    lo, hi = system.U
    axes = [np.linspace(a, b, per_axis) for a, b in zip(lo, hi)]
    return np.array(list(itertools.product(*axes)), float).reshape(-1, len(lo))


def reference_region(system: System, grid: int, per_axis: int | None = None, rounds: int = 100_000) -> GridDOA:
    """N on a grid of `grid` points per axis over X (the module docstring), with `per_axis`
    controls per input (default: enough that one control step moves the linearised successor
    by at most one grid spacing, |B_i| du <= h, from 21 to 201); `V` holds each joined
    point's round (its steps to the target), inf elsewhere. Bounded by counts: stops at the
    fixed point or after `rounds` rounds."""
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
            y = system.at_input(u).f_torch(torch.from_numpy(x)).numpy()
            i = np.rint((y - system.lo) / h).astype(np.int64)
            inside = np.all((y >= system.lo) & (y <= system.hi) & np.isfinite(y), 1)
            i = np.clip(i, 0, grid - 1)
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
