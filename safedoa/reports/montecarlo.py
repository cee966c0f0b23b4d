"""The true safe DOA and a certified region's share of it, by Monte Carlo: the measure for
3 dimensions and more, where a grid over X is coarse (15^3 or 11^4 points).

Uniform points of X (a fixed seed) are simulated one by one in plain float64 (the system's
torch map, nothing of the certificate code) until they enter the quadratic ROA {V_P <= c2}
(a certified safe ROA: its points stay safe and converge) or leave S, for at most `steps`
steps. A point still undecided then counts as outside the safe DOA, which only makes the
soundness count (certified points outside the DOA) stricter. Shares come with 95%
confidence intervals (normal approximation to the binomial).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch


def in_safe_doa(system, P, c2, x, steps: int = 6000) -> np.ndarray:
    """For points x (batch, n): does the trajectory reach {V_P <= c2} within `steps` steps,
    with g < 1 (in S) at every state before?"""
    x = torch.as_tensor(np.asarray(x, dtype=np.float64))
    P = torch.as_tensor(np.asarray(P, dtype=np.float64))
    idx, inside = torch.arange(len(x)), torch.zeros(len(x), dtype=torch.bool)
    with torch.no_grad():
        for _ in range(steps):
            there = torch.einsum("bi,ij,bj->b", x, P, x) <= c2
            inside[idx[there]] = True
            go = ~there & (system.g_torch(x) < 1) & torch.isfinite(x).all(1)
            idx, x = idx[go], x[go]
            if not len(idx):
                break
            x = system.f_torch(x)
    return inside.numpy()


@dataclass(frozen=True)
class Share:
    """k of n: the share p = k / n and the half width of its 95% confidence interval."""

    k: int
    n: int

    @property
    def p(self) -> float:
        return self.k / self.n if self.n else math.nan

    @property
    def half_width(self) -> float:
        return 1.96 * math.sqrt(max(self.p * (1 - self.p), 1e-300) / self.n) if self.n else math.nan

    def __str__(self) -> str:
        return f"{100 * self.p:.2f}% +- {100 * self.half_width:.2f}%"


def monte_carlo(region, samples: int = 200_000, seed: int = 0, steps: int = 6000) -> dict:
    """A certified region (`region.Region`) against `samples` uniform points of X: the true
    safe DOA's share of X, the certified share of X and of the DOA (`Share`s), the certified
    points outside the DOA (0 for a sound certificate) and which part of the region first
    holds each certified point."""
    system = region.system
    x = system.lo + (system.hi - system.lo) * np.random.default_rng(seed).random((samples, system.n))
    doa = in_safe_doa(system, region.P, region.c2, x, steps)
    certified, part = region.contains(x)
    names, counts = np.unique(np.asarray(part, dtype=object)[certified].astype(str), return_counts=True)
    return {"samples": samples, "seed": seed, "steps": steps,
            "true_doa": Share(int(doa.sum()), samples), "certified": Share(int(certified.sum()), samples),
            "certified_of_doa": Share(int((certified & doa).sum()), int(doa.sum())),
            "certified_outside_doa": int((certified & ~doa).sum()),
            "parts": dict(zip(names.tolist(), counts.tolist()))}


def shares_by_grid(region, shapes, samples: int = 50_000, seed: int = 0, steps: int = 6000,
                   progress: bool = False) -> dict:
    """The certified share of the true safe DOA (a `Share` per grid, Monte Carlo over
    `samples` points) when the region's core grows on each grid of `shapes` (cells per
    axis), with the certificate's other growth settings: how the share follows the grid.
    On the certificate's own grid, its own cells are counted."""
    import dataclasses

    from ..certificates.grow import Growth, grow_region

    system = region.system
    x = system.lo + (system.hi - system.lo) * np.random.default_rng(seed).random((samples, system.n))
    doa = in_safe_doa(system, region.P, region.c2, x, steps)
    out = {}
    for shape in shapes:
        if tuple(shape) == tuple(region.cells.shape):
            cells, seconds = region.cells, region.cert["growth"]["times"]["total_s"]
        else:
            grown = grow_region(system, region.core(), Growth.recorded(region.cert["growth"], shape=tuple(shape)),
                                progress=progress)
            cells, seconds = grown.cells, grown.times["total_s"]
        inside, _ = dataclasses.replace(region, cells=cells).contains(x)
        out["x".join(map(str, shape))] = {"share": Share(int((inside & doa).sum()), int(doa.sum())),
                                           "outside_doa": int((inside & ~doa).sum()), "growth_s": seconds}
    return out
