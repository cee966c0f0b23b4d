"""Figures in the paper's style: value functions, obstacles, the true safe DOA, ROAs.

Every function draws on a given matplotlib Axes and returns it, so notebooks compose
figures from a few calls. Colours follow the paper: neural ROA blue, quadratic ROA dashed
red; obstacles are grey discs, the true safe DOA is black.
"""
from __future__ import annotations

import numpy as np
import torch

from .systems import System

OBSTACLE = dict(colors="0.35")
TRUE_DOA = dict(colors="k", linewidths=1.6)


def _mesh(system: System, dims=(0, 1), res: int = 400):
    lo, hi = system.lo, system.hi
    a = np.linspace(lo[dims[0]], hi[dims[0]], res)
    b = np.linspace(lo[dims[1]], hi[dims[1]], res)
    A, B = np.meshgrid(a, b, indexing="ij")
    pts = np.zeros((A.size, system.n))
    pts[:, dims[0]], pts[:, dims[1]] = A.ravel(), B.ravel()
    return A, B, pts


def label_axes(ax, system: System, dims=(0, 1)):
    ax.set_xlabel(f"${system.states[dims[0]]}$".replace("x", "x_"))
    ax.set_ylabel(f"${system.states[dims[1]]}$".replace("x", "x_"))
    ax.set_xlim(system.lo[dims[0]], system.hi[dims[0]])
    ax.set_ylim(system.lo[dims[1]], system.hi[dims[1]])
    ax.set_aspect("equal")
    return ax


def draw_obstacles(ax, system: System, dims=(0, 1), res: int = 400):
    """Fill {g >= 1} (the unsafe set) in the plane of `dims` through the origin."""
    if not system.g:
        return ax
    A, B, pts = _mesh(system, dims, res)
    g = system.g_torch(torch.from_numpy(pts)).numpy().reshape(A.shape)
    ax.contourf(A, B, g, levels=[1, np.inf], colors=["0.6"], alpha=0.8)
    ax.contour(A, B, g, levels=[1], **OBSTACLE)
    return ax


def draw_region(ax, axes, inside: np.ndarray, label=None, **style):
    """The boundary of a region given on a 2-D grid (axes, boolean mask)."""
    ax.contour(axes[0], axes[1], inside.T.astype(float), levels=[0.5], **style)
    if label:  # contour sets carry no legend entry of their own
        ax.plot([], [], color=style.get("colors", "k"), linestyle=style.get("linestyles", "-"),
                label=label)
    return ax


def draw_field(ax, axes, Z: np.ndarray, levels=20, cmap="viridis", label=None):
    """Filled contours of a grid function Z (shape (len(axes[0]), len(axes[1]))) with a colour bar."""
    cf = ax.contourf(axes[0], axes[1], Z.T, levels=levels, cmap=cmap)
    ax.figure.colorbar(cf, ax=ax, label=label)
    return ax
