"""The ground truth of a robust safe DOA: an outer estimate by adversaries (ours, beyond the
paper: its future work, Section XI; DESIGN.md "A robust safe DOA").

For x+ = f(x, theta), theta free to take any value of the box Theta at every step,

    D_Theta = { x0 : for every sequence (theta_k) in Theta, every x_k is in S and x_k -> 0 }.

No finite simulation proves that a point lies in D_Theta, but one sequence that drives a
trajectory out of S (or to a state that is not finite) proves that it does not. So what no
adversary of a family breaks is an over-approximation of D_Theta, and a certified share
measured against it is a lower bound of the true share. The adversaries (`adversaries`):

- constant: theta at a vertex of Theta, or its centre, at every step (a constant but unknown
  theta is the special case whose DOA contains D_Theta);
- switching: theta_k uniform in Theta, independently at every step (seeded);
- greedy: at each step the candidate theta (Theta's vertices and centre) that maximises
  V_P(f(x, theta)) (away from the origin), or g(f(x, theta)) (towards the obstacle).

`robust_value_iteration` is the second estimate, on a grid (2-D): the robust Zubov equation
iterated with the sup over a grid of theta.

A point is broken when its trajectory under some adversary leaves S or stops being finite
within `steps` steps; it stops being followed once |x|_inf <= `near` (close to the origin:
a point there is not broken, which keeps the estimate an over-approximation whatever
happens later). `counterexample` replays the adversary on one point and returns its theta
sequence, re-checked by plain float evaluation of f(x, theta) and g.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm.auto import tqdm

from .systems import System
from .values import lyapunov_matrix


@dataclass(frozen=True)
class Adversary:
    """One way of choosing theta_k: `kind` "constant" (`theta`), "switching" (`seed`) or
    "greedy" (`score`: "V" for V_P(f(x, theta)), "g" for g(f(x, theta)))."""

    name: str
    kind: str
    theta: tuple = ()
    seed: int = 0
    score: str = ""


def _vertices(system: System) -> np.ndarray:
    lo, hi = system.Theta
    p = len(lo)
    return np.array([[hi[d] if (k >> d) & 1 else lo[d] for d in range(p)] for k in range(2 ** p)])


def adversaries(system: System, seed: int = 0) -> list[Adversary]:
    """The constant vertices and centre, one random switching and the two greedy adversaries."""
    lo, hi = system.Theta
    out = [Adversary(f"constant {tuple(float(v) for v in t)}", "constant", tuple(float(v) for v in t))
           for t in np.unique(np.vstack([_vertices(system), (lo + hi)[None] / 2]), axis=0)]
    out.append(Adversary(f"switching (seed {seed})", "switching", seed=seed))
    out.append(Adversary("greedy on V_P", "greedy", score="V"))
    if system.g:
        out.append(Adversary("greedy on g", "greedy", score="g"))
    return out


@dataclass
class Outer:
    """For each point: `broken` (some adversary drove it out of S), `by` (the first adversary
    that did, "" for none), `step` (when it left S, -1), `undecided` (neither broken nor near
    the origin after `steps`: kept in the estimate); `adversaries` their names."""

    broken: np.ndarray
    by: list
    step: np.ndarray
    undecided: np.ndarray
    adversaries: tuple = ()
    steps: int = 0
    counts: dict = field(default_factory=dict)  # points broken by each adversary


class _Chooser:
    def __init__(self, system: System, adversary: Adversary, P: np.ndarray, dtype=torch.float64):
        self.s, self.a = system, adversary
        self.P = torch.as_tensor(P, dtype=dtype)
        lo, hi = system.Theta
        self.lo, self.hi = torch.as_tensor(lo, dtype=dtype), torch.as_tensor(hi, dtype=dtype)
        self.cands = torch.as_tensor(np.vstack([_vertices(system), (lo + hi)[None] / 2]), dtype=dtype)
        self.gen = torch.Generator().manual_seed(adversary.seed)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        N, a = x.shape[0], self.a
        if a.kind == "constant":
            return torch.as_tensor(a.theta, dtype=x.dtype).expand(N, -1)
        if a.kind == "switching":
            u = torch.rand(N, len(self.lo), generator=self.gen, dtype=x.dtype)
            return self.lo + (self.hi - self.lo) * u
        best, arg = None, None  # greedy: the candidate with the largest score
        for t in self.cands:
            theta = t.expand(N, -1)
            y = self.s.f_theta_torch(x, theta)
            sc = torch.einsum("bi,ij,bj->b", y, self.P, y) if a.score == "V" else self.s.g_torch(y)
            sc = torch.nan_to_num(sc, nan=torch.inf)
            if best is None:
                best, arg = sc, theta.clone()
            else:
                take = sc > best
                best, arg = torch.where(take, sc, best), torch.where(take[:, None], theta, arg)
        return arg


def _follow(system: System, chooser, x: torch.Tensor, steps: int, near: float, record: bool = False):
    """(broken, step, undecided[, thetas]) of the points x under one adversary."""
    N = x.shape[0]
    broken = ~(system.g_torch(x) < 1)
    step = torch.where(broken, 0, -1)
    alive = ~broken & (x.abs().amax(1) > near)
    thetas = []
    for k in range(1, steps + 1):
        idx = alive.nonzero()[:, 0]
        if idx.numel() == 0:
            break
        theta = chooser(x[idx])
        if record:
            thetas.append(theta)
        y = system.f_theta_torch(x[idx], theta)
        out = ~(torch.isfinite(y).all(1) & (system.g_torch(y) < 1))
        x = x.clone()
        x[idx] = y
        hit = idx[out]
        broken[hit], step[hit] = True, k
        alive[hit] = False
        alive[idx[~out]] = y[~out].abs().amax(1) > near
    undecided = alive
    return (broken, step, undecided, thetas) if record else (broken, step, undecided)


def outer_estimate(system: System, x0, steps: int = 3000, P=None, seed: int = 0, near: float = 1e-9,
                   progress: bool = False) -> Outer:
    """The points of x0 (N, n) that no adversary of `adversaries` breaks in `steps` steps
    (see the module docstring); P for the greedy V_P adversary (default: the Lyapunov
    matrix of the linearisation at Theta's centre)."""
    x = torch.as_tensor(np.asarray(x0, dtype=np.float64))
    if x.ndim != 2 or x.shape[1] != system.n:
        raise ValueError(f"outer_estimate: points of shape (N, {system.n}) needed, got {tuple(x.shape)}")
    P = lyapunov_matrix(system.nominal().A) if P is None else np.asarray(P, float)
    advs = adversaries(system, seed)
    N = x.shape[0]
    broken, step = np.zeros(N, bool), np.full(N, -1)
    by, undecided, counts = [""] * N, np.zeros(N, bool), {}
    for a in tqdm(advs, desc="robust DOA: adversaries", unit="adversary", disable=not progress):
        b, k, u = (t.numpy() for t in _follow(system, _Chooser(system, a, P), x, steps, near))
        counts[a.name] = int(b.sum())
        new = b & ~broken
        for i in np.nonzero(new)[0]:
            by[i] = a.name
        step[new] = k[new]
        broken |= b
        undecided |= u
    return Outer(broken, by, step, undecided & ~broken, tuple(a.name for a in advs), steps, counts)


def counterexample(system: System, x0, adversary: Adversary, steps: int = 3000, P=None, near: float = 1e-9):
    """The theta sequence by which `adversary` drives x0 out of S, and the states, re-checked
    by plain float evaluation of f(x, theta) (`System.evaluate_point`) and of g; None if it
    does not break x0 within `steps`."""
    P = lyapunov_matrix(system.nominal().A) if P is None else np.asarray(P, float)
    x = torch.as_tensor(np.asarray(x0, dtype=np.float64))[None]
    b, k, _, thetas = _follow(system, _Chooser(system, adversary, P), x, steps, near, record=True)
    if not bool(b[0]):
        return None
    seq = [t[0].numpy().copy() for t in thetas]
    states = [np.asarray(x0, float)]
    for theta in seq:
        states.append(system.evaluate_point(states[-1], theta))
    last = states[-1]
    if np.all(np.isfinite(last)) and system.g_point(last) < 1:
        raise RuntimeError("the replayed theta sequence does not break the point in plain float evaluation")
    return {"thetas": np.array(seq), "states": np.array(states), "step": int(k[0]), "adversary": adversary.name}


def robust_value_iteration(system: System, grid: int, per_axis: int = 11, **kwargs):
    """The second estimate (2-D and small grids): the robust Zubov equation
    W(x) = sup_theta [1 - (1 - W(f(x, theta))) exp(-alpha(x))] iterated on a grid over X,
    the sup over `per_axis` values of each disturbance (end points included), W(f)
    interpolated (`values.value_iteration` with its boundary conditions; xi, gamma, alpha
    of the states alone, P of the system at Theta's centre). {W < 1} estimates D_Theta: not
    a bound either way (a finite theta grid and interpolation), beside the outer estimate."""
    from .values import ValueFunctions, value_iteration

    lo, hi = system.Theta
    mesh = np.meshgrid(*[np.linspace(a, b, per_axis if b > a else 1) for a, b in zip(lo, hi)], indexing="ij")
    thetas = np.stack([m.ravel() for m in mesh], 1) if len(lo) else np.zeros((1, 0))

    def images(x):
        return [system.f_theta_torch(x, torch.as_tensor(t, dtype=x.dtype).expand(len(x), -1)).numpy()
                for t in thetas]

    return value_iteration(ValueFunctions(system.nominal()), grid, images=images, **kwargs)
