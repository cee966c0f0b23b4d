"""The ground truth of a robust safe DOA: an outer estimate by adversaries (ours, beyond the
paper: its future work, Section XII; the book's chapter 18, "A robust safe DOA").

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
  V_P(f(x, theta)) (away from the origin), or g(f(x, theta)) (towards the obstacle);
- value-guided, where a learned value W is given: the candidate that maximises
  W(f(x, theta)), the robust Zubov equation's sup taken greedily.

`adversarial_values` sums alpha along each adversary's trajectories: the learner's data
targets (the largest sum is a lower bound of the robust V, which is a sup over all sequences).

`robust_value_iteration` is the second estimate, on a grid (2-D): the robust Zubov equation
iterated with the sup over a grid of theta.

A point is broken when its trajectory under some adversary, within `steps` steps, leaves S
or stops being finite ("left S"), settles elsewhere (a step shorter than STALL at least
SETTLED from the origin: it is held at another equilibrium, "settled"), or goes beyond
FAR times the box ("diverged"), the rules of the nominal simulation (`values.ValueFunctions`).
It stops being followed once |x|_inf <= `near` (close to the origin: a point there is not
broken, which keeps the estimate an over-approximation whatever happens later); a point
neither broken nor near the origin after `steps` steps is "undecided", and kept.
`counterexample` replays the adversary on one point and returns its theta sequence and
states, the break re-checked by plain float evaluation of f(x, theta) and g.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from ..problem.systems import System
from .values import GridDOA, grid_axes, grid_points, lyapunov_matrix

NEAR = 1e-6     # |x|_inf at most this: near the origin, no longer followed
STALL = 1e-10   # a step shorter than this ...
SETTLED = 1e-3  # ... at least this far from the origin: settled at another equilibrium
FAR = 1000.0    # |x|_inf beyond FAR times the largest |bound| of X: diverged
REASONS = ("", "left S", "settled", "diverged")


@dataclass(frozen=True)
class Adversary:
    """One way of choosing theta_k: `kind` "constant" (`theta`), "switching" (`seed`) or
    "greedy" (`score`: "V" for V_P(f(x, theta)), "g" for g(f(x, theta)), "W" for a learned
    value W(f(x, theta)), value-guided)."""

    name: str
    kind: str
    theta: tuple = ()
    seed: int = 0
    score: str = ""


def vertices(system: System) -> np.ndarray:
    """The 2^p vertices of Theta (p the number of disturbances), one per row."""
    lo, hi = system.Theta
    p = len(lo)
    return np.array([[hi[d] if (k >> d) & 1 else lo[d] for d in range(p)] for k in range(2 ** p)])


def adversaries(system: System, seed: int = 0, value: bool = False) -> list[Adversary]:
    """The constant vertices and centre, one random switching and the two greedy adversaries
    (and, with `value`, the value-guided one)."""
    lo, hi = system.Theta
    out = [Adversary(f"constant {tuple(float(v) for v in t)}", "constant", tuple(float(v) for v in t))
           for t in np.unique(np.vstack([vertices(system), (lo + hi)[None] / 2]), axis=0)]
    out.append(Adversary(f"switching (seed {seed})", "switching", seed=seed))
    out.append(Adversary("greedy on V_P", "greedy", score="V"))
    if system.g:
        out.append(Adversary("greedy on g", "greedy", score="g"))
    if value:
        out.append(Adversary("greedy on W", "greedy", score="W"))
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
    why: list = field(default_factory=list)  # per point: how the first adversary broke it (REASONS)


class _Chooser:
    def __init__(self, system: System, adversary: Adversary, P: np.ndarray, dtype=torch.float64, W=None):
        if adversary.score == "W" and W is None:
            raise ValueError(f"the adversary {adversary.name!r} needs a value W (a function of x)")
        self.s, self.a, self.W = system, adversary, W
        self.P = torch.as_tensor(P, dtype=dtype)
        lo, hi = system.Theta
        self.lo, self.hi = torch.as_tensor(lo, dtype=dtype), torch.as_tensor(hi, dtype=dtype)
        self.cands = torch.as_tensor(np.vstack([vertices(system), (lo + hi)[None] / 2]), dtype=dtype)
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
            if a.score == "W":
                with torch.no_grad():
                    sc = self.W(y).reshape(-1).to(y.dtype)
            else:
                sc = torch.einsum("bi,ij,bj->b", y, self.P, y) if a.score == "V" else self.s.g_torch(y)
            sc = torch.nan_to_num(sc, nan=torch.inf)
            if best is None:
                best, arg = sc, theta.clone()
            else:
                take = sc > best
                best, arg = torch.where(take, sc, best), torch.where(take[:, None], theta, arg)
        return arg


def _breaks(system: System, x, y) -> torch.Tensor:
    """For each step x -> y: 0 (none), or the index in REASONS of how it breaks."""
    far = FAR * float(np.max(np.abs(system.domain)))
    size = torch.nan_to_num(y.abs().amax(1), nan=torch.inf)
    why = torch.zeros(len(y), dtype=torch.int64)
    why = torch.where(((y - x).abs().amax(1) < STALL) & (size >= SETTLED), 2, why)
    why = torch.where(size > far, 3, why)
    return torch.where(~(torch.isfinite(y).all(1) & (system.g_torch(y) < 1)), 1, why)


def _follow(system: System, chooser, x: torch.Tensor, steps: int, near: float, record: bool = False):
    """(why, step, undecided[, thetas]) of the points x under one adversary (why: the index
    in REASONS of how each broke, 0 for none)."""
    why = torch.where(system.g_torch(x) < 1, 0, 1)
    step = torch.where(why > 0, 0, -1)
    alive = (why == 0) & (x.abs().amax(1) > near)
    thetas = []
    for k in range(1, steps + 1):
        idx = alive.nonzero()[:, 0]
        if idx.numel() == 0:
            break
        theta = chooser(x[idx])
        if record:
            thetas.append(theta)
        y = system.f_theta_torch(x[idx], theta)
        w = _breaks(system, x[idx], y)
        x = x.clone()
        x[idx] = y
        hit = w > 0
        why[idx[hit]], step[idx[hit]] = w[hit], k
        alive[idx[hit]] = False
        alive[idx[~hit]] = y[~hit].abs().amax(1) > near
    return (why, step, alive, thetas) if record else (why, step, alive)


def outer_estimate(system: System, x0, steps: int = 20000, P=None, seed: int = 0, near: float = NEAR,
                   progress: bool = False, W=None) -> Outer:
    """The points of x0 (N, n) that no adversary of `adversaries` breaks in `steps` steps
    (see the module docstring; 20000 as the nominal simulation's `max_steps`: a machine that
    slips poles drifts for thousands of steps before it is FAR); P for the greedy V_P
    adversary (default: the Lyapunov matrix of the linearisation at Theta's centre). `W`: a
    learned value (a torch function of x, e.g. a network trained on Theta's centre), for the
    value-guided adversary that picks the theta maximising W(f(x, theta))."""
    x = torch.as_tensor(np.asarray(x0, dtype=np.float64))
    if x.ndim != 2 or x.shape[1] != system.n:
        raise ValueError(f"outer_estimate: points of shape (N, {system.n}) needed, got {tuple(x.shape)}")
    P = lyapunov_matrix(system.nominal().A) if P is None else np.asarray(P, float)
    advs = adversaries(system, seed, value=W is not None)
    N = x.shape[0]
    broken, step = np.zeros(N, bool), np.full(N, -1)
    by, why, undecided, counts = [""] * N, [""] * N, np.zeros(N, bool), {}
    for a in tqdm(advs, desc="robust DOA: adversaries", unit="adversary", disable=not progress):
        w, k, u = (t.numpy() for t in _follow(system, _Chooser(system, a, P, W=W), x, steps, near))
        b = w > 0
        counts[a.name] = int(b.sum())
        new = b & ~broken
        for i in np.nonzero(new)[0]:
            by[i], why[i] = a.name, REASONS[w[i]]
        step[new] = k[new]
        broken |= b
        undecided |= u
    return Outer(broken, by, step, undecided & ~broken, tuple(a.name for a in advs), steps, counts, why)


def outer_grid(system: System, grid: int, P=None, steps: int = 20000, progress: bool = False) -> GridDOA:
    """The outer estimate on a grid of `grid` points per axis over X, as a `values.GridDOA`
    (`inside`: what no adversary breaks; V: 0 there, inf elsewhere; `counts`: points broken by
    each adversary), so that areas are counted as those of the true safe DOA are."""
    axes = grid_axes(system, grid)
    out = outer_estimate(system, grid_points(axes), steps=steps, P=P, progress=progress)
    shape = (int(grid),) * system.n
    return GridDOA(system=system.name, grid=int(grid), axes=axes, inside=~out.broken.reshape(shape),
                   V=np.where(out.broken, np.inf, 0.0).reshape(shape), counts=out.counts, volume=system.volume)


def counterexample(system: System, x0, adversary: Adversary, steps: int = 3000, P=None, near: float = NEAR,
                   W=None):
    """The theta sequence by which `adversary` breaks x0, the states and how ("why", one of
    REASONS), re-checked by plain float evaluation of f(x, theta) (`System.evaluate_point`)
    and of g; None if it does not break x0 within `steps`. `W`: the value-guided adversary's."""
    P = lyapunov_matrix(system.nominal().A) if P is None else np.asarray(P, float)
    x = torch.as_tensor(np.asarray(x0, dtype=np.float64))[None]
    w, k, _, thetas = _follow(system, _Chooser(system, adversary, P, W=W), x, steps, near, record=True)
    if not int(w[0]):
        return None
    seq = [t[0].numpy().copy() for t in thetas]
    states = [np.asarray(x0, float)]
    for theta in seq:
        states.append(system.evaluate_point(states[-1], theta))
    S = np.array(states)
    last = torch.from_numpy(S[-2:-1]) if len(S) > 1 else torch.from_numpy(S[-1:])
    again = int(_breaks(system, last, torch.from_numpy(S[-1:]))[0]) if len(S) > 1 else \
        int(not system.g_point(S[-1]) < 1)
    if again != int(w[0]):
        raise RuntimeError("the replayed theta sequence does not break the point in plain float evaluation")
    return {"thetas": np.array(seq), "states": S, "step": int(k[0]), "adversary": adversary.name,
            "why": REASONS[int(w[0])]}


def adversarial_values(system: System, values, z, cap: float = float("inf"), seed: int = 0) -> torch.Tensor:
    """V at the points z (N, n) as the largest sum of gamma alpha along the trajectories of
    the adversaries of `adversaries` (`values`: a `values.ValueFunctions` of the system at
    Theta's centre, whose gamma, alpha and rules of simulation are those of the states; the
    greedy V_P adversary takes its P): inf where any of them leaves S, diverges, settles
    elsewhere, stays undecided or passes `cap`. The robust V is the sup over all sequences,
    so a finite value here is a lower bound of it, and inf means z is not in D_Theta (or
    its V is above `cap`)."""
    V = None
    for a in adversaries(system, seed):
        choose = _Chooser(system, a, values.P, dtype=z.dtype)
        sim = values.simulate(z, cap=cap, step=lambda x: system.f_theta_torch(x, choose(x)))
        V = sim.V if V is None else torch.maximum(V, sim.V)
    return V


def theta_grid(system: System, per_axis: int) -> np.ndarray:
    """`per_axis` equally spaced values of each disturbance, end points included (one where
    its interval is a point), as the rows of their product grid; one empty row without any."""
    lo, hi = system.Theta
    if not len(lo):
        return np.zeros((1, 0))
    mesh = np.meshgrid(*[np.linspace(a, b, per_axis if b > a else 1) for a, b in zip(lo, hi)], indexing="ij")
    return np.stack([m.ravel() for m in mesh], 1)


def robust_value_iteration(system: System, grid: int, per_axis: int = 11, **kwargs):
    """The second estimate (2-D and small grids): the robust Zubov equation
    W(x) = sup_theta [1 - (1 - W(f(x, theta))) exp(-alpha(x))] iterated on a grid over X,
    the sup over `per_axis` values of each disturbance (end points included), W(f)
    interpolated (`values.value_iteration` with its boundary conditions; xi, gamma, alpha
    of the states alone, P of the system at Theta's centre). {W < 1} estimates D_Theta: not
    a bound either way (a finite theta grid and interpolation), beside the outer estimate."""
    from .values import ValueFunctions, value_iteration

    thetas = theta_grid(system, per_axis)

    def images(x):
        return [system.f_theta_torch(x, torch.as_tensor(t, dtype=x.dtype).expand(len(x), -1)).numpy()
                for t in thetas]

    return value_iteration(ValueFunctions(system.nominal()), grid, images=images, **kwargs)
