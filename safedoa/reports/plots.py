"""Figures in the paper's style: value functions, obstacles, the true safe DOA, ROAs.

Every function draws on a given matplotlib Axes and returns it, so notebooks compose
figures from a few calls. Colours follow the paper: neural ROA blue, quadratic ROA dashed
red; obstacles are grey discs, the true safe DOA is black.
"""
from __future__ import annotations

import numpy as np
import torch

from ..problem.systems import System

OBSTACLE = dict(colors="0.35")
TRUE_DOA = dict(colors="k", linewidths=1.2)


def _mesh(system: System, dims=(0, 1), res: int = 400):
    lo, hi = system.lo, system.hi
    a = np.linspace(lo[dims[0]], hi[dims[0]], res)
    b = np.linspace(lo[dims[1]], hi[dims[1]], res)
    A, B = np.meshgrid(a, b, indexing="ij")
    pts = np.zeros((A.size, system.n))
    pts[:, dims[0]], pts[:, dims[1]] = A.ravel(), B.ravel()
    return A, B, pts


def _tex(symbol) -> str:
    import sympy as sp

    return f"${sp.latex(symbol)}$"


def label_axes(ax, system: System, dims=(0, 1)):
    ax.set_xlabel(_tex(system.states[dims[0]]))
    ax.set_ylabel(_tex(system.states[dims[1]]))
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
    if (g >= 1).any():  # a legend entry, as contour sets carry none of their own
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((A.min(), B.min()), 0, 0, facecolor="0.6", alpha=0.8, edgecolor="0.3",
                               label="obstacle (g >= 1)"))
    return ax


def draw_region(ax, axes, inside: np.ndarray, label=None, fill=None, **style):
    """The boundary of a region given on a 2-D grid (axes, boolean mask), filled with the
    colour `fill` if given."""
    if fill is not None:
        ax.contourf(axes[0], axes[1], inside.T.astype(float), levels=[0.5, 1.5], colors=[fill], alpha=0.6)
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


def slice_doa(system: System, dims=(0, 1), res: int = 201, folder=None):
    """The true safe DOA on the plane of `dims` through the origin, by simulation:
    (axes, mask of shape (res, res)). With `folder`, kept there and read back
    (`fileio.cached_arrays`, keyed as `values.cached_safe_doa` is)."""
    from ..base.fileio import cached_arrays
    from ..truth.values import ValueFunctions, cache_path

    A, B, pts = _mesh(system, dims, res)

    def compute():
        return {"inside": ValueFunctions(system).simulate(torch.from_numpy(pts)).in_doa.numpy().reshape(A.shape)}

    inside = (compute() if folder is None else
              cached_arrays(cache_path(system, f"slice-{dims[0]}-{dims[1]}-{int(res)}", folder), ("inside",), compute))["inside"]
    return [A[:, 0], B[0]], inside


def draw_certificate(ax, system: System, W, P, c2, w1, w2, dims=(0, 1), res: int = 201, doa=None, cells=None,
                     folder=None, lyapunov=(None, -np.inf)):
    """Phase-plane panel of a certificate: obstacles, true safe DOA (black), quadratic ROA
    {V_P <= c2} (dashed red), neural ROA {W_N <= w2} (blue), {W_N <= w1} (thin blue, paper
    form only: w1 None skips it) and the certified region with its grown cells (`cells`, a
    `grow.Cells`; green), and a certified Lyapunov core {L <= level} (`lyapunov`: (L, level);
    purple). `doa`: the true safe DOA on the panel, (axes, mask), where it is simulated
    already; otherwise `slice_doa(..., folder=folder)`."""
    A, B, pts = _mesh(system, dims, res)
    axes = [A[:, 0], B[0]]
    with torch.no_grad():
        Wv = np.full(A.shape, np.inf) if W is None else W(torch.from_numpy(pts)).numpy().reshape(A.shape)
    V = np.einsum("bi,ij,bj->b", pts, P, pts).reshape(A.shape)
    draw_obstacles(ax, system, dims, res)
    axes_doa, inside = doa if doa is not None else slice_doa(system, dims, res, folder)
    draw_region(ax, axes_doa, inside, label="true safe DOA", fill="0.85", **TRUE_DOA)
    neural = Wv <= w2 if w2 is not None and np.isfinite(w2) else np.zeros(A.shape, bool)
    L, level = lyapunov
    core_L = np.zeros(A.shape, bool)
    if L is not None and np.isfinite(level):
        from ..enclosures.bounds import SymbolicFunction

        with torch.no_grad():
            core_L = (SymbolicFunction(L, system.states)(torch.from_numpy(pts)) <= level).numpy().reshape(A.shape)
    if cells is not None:
        grown = cells.contains(pts).reshape(A.shape) | neural | (V <= c2) | core_L
        draw_region(ax, axes, grown, label="grown region (verified reachability)", fill="#b7e4b0",
                    colors="g", linewidths=1.2)
    draw_region(ax, axes, V <= c2, label=f"quadratic ROA ($V_P \\leq {c2:.4g}$)", colors="r", linestyles="--")
    if core_L.any():
        draw_region(ax, axes, core_L, label=f"Lyapunov core ($L \\leq {level:.4g}$)", colors="purple", linewidths=1.4)
    if neural.any():
        draw_region(ax, axes, neural, label=f"neural ROA ($W_N \\leq {w2:.4g}$)", colors="b", linewidths=1.8)
        if w1 is not None:
            draw_region(ax, axes, Wv <= w1, colors="b", linewidths=0.6, linestyles=":")
    label_axes(ax, system, dims)
    if system.n > 2:
        ax.set_title("slice through the origin", fontsize=9)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    return ax


def draw_robust(ax, system: System, contains, P, c2, dims=(0, 1), res: int = 121, steps: int = 20000,
                W=None, w2=None):
    """Phase-plane panel of a robust certificate (a system with disturbances): obstacles, the
    nominal safe DOA (at Theta's centre; grey), the outer estimate of the robust safe DOA
    (what no adversary of `robust.outer_estimate` breaks in `steps` steps; light blue), the
    quadratic ROA {V_P <= c2} (dashed red), the neural ROA {W_N <= w2} where a network `W`
    has a certified level `w2` (blue) and the certified robust region (`contains`, a
    function of points (k, n) -> mask; green)."""
    from ..truth.robust import outer_estimate

    A, B, pts = _mesh(system, dims, res)
    axes = [A[:, 0], B[0]]
    draw_obstacles(ax, system, dims, res)
    nominal = outer_estimate(system.nominal(), pts, steps=steps, P=P).broken
    outer = outer_estimate(system, pts, steps=steps, P=P).broken
    draw_region(ax, axes, ~nominal.reshape(A.shape), label="nominal safe DOA (Theta's centre)", fill="0.85",
                **TRUE_DOA)
    draw_region(ax, axes, ~outer.reshape(A.shape), label="robust safe DOA, outer estimate", fill="#9ecae1",
                colors="tab:blue", linewidths=1.0)
    V = np.einsum("bi,ij,bj->b", pts, P, pts).reshape(A.shape)
    draw_region(ax, axes, V <= c2, label=f"quadratic ROA ($V_P \\leq {c2:.4g}$)", colors="r", linestyles="--")
    if W is not None and w2 is not None and np.isfinite(w2):
        with torch.no_grad():
            neural = W(torch.from_numpy(pts)).numpy().reshape(A.shape) <= w2
        draw_region(ax, axes, neural, label=f"neural ROA ($W_N \\leq {w2:.4g}$)", colors="b", linewidths=1.4)
    draw_region(ax, axes, contains(pts).reshape(A.shape), label="certified robust region", colors="g",
                linewidths=1.8)
    label_axes(ax, system, dims)
    theta = ", ".join(f"${_tex(t).strip('$')} \\in [{lo:g}, {hi:g}]$" for t, lo, hi in system.disturbances)
    ax.set_title(f"{system.name}: {theta}" + (" (slice through the origin)" if system.n > 2 else ""), fontsize=9)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    return ax


def draw_controlled(ax, region, kappa, res: int = 201, trajectories: int = 6, steps: int = 400, reference=None,
                    dims=(0, 1)):
    """Phase plane of a certificate of a system with inputs (the book's chapter 11), in the
    plane of `dims` through the origin (a slice of a larger system): obstacles, the safe DOA
    without control (u = 0; grey, often only the origin; in 2-D), the reference estimate of
    the safe null-controllability region N (`reference`, a `values.GridDOA`, by default
    `truth.control.reference_region` on `res` points per axis in 2-D and 101 beyond, its
    slice; light blue: an estimate, not a proof), the quadratic core {V_P <= c2} of the
    feedback K x (dashed red), the certified region R (green) and closed-loop trajectories of
    the certificate's own feedback `kappa` (a `control.Controller`, each control held for
    its steps) from `trajectories` points of R in the plane (black, projected)."""
    from ..certificates.control import closed_loop
    from ..truth.control import reference_region
    from ..truth.values import ValueFunctions, safe_doa_grid

    system = region.system
    A, B, pts = _mesh(system, dims, res)
    axes = [A[:, 0], B[0]]
    draw_obstacles(ax, system, dims, res)
    zero = system.at_input(np.zeros(len(system.inputs)))
    if zero.spectral_radius >= 1:  # unstable or marginal without control: no neighbourhood of 0 is attracted
        ax.plot([0], [0], "k+", ms=7, label="safe DOA without control: the origin alone")
    elif system.n == 2:
        free = safe_doa_grid(ValueFunctions(zero), res)
        draw_region(ax, free.axes, free.inside, label="safe DOA without control ($u = 0$)", fill="0.75", **TRUE_DOA)
    ref = reference if reference is not None else reference_region(system, res if system.n == 2 else 101)
    at = tuple(slice(None) if d in dims else int(np.argmin(np.abs(ref.axes[d]))) for d in range(system.n))
    draw_region(ax, [ref.axes[d] for d in dims], ref.inside[at], fill="#9ecae1", colors="tab:blue", linewidths=1.0,
                label="safe null-controllability region, reference estimate")
    V = np.einsum("bi,ij,bj->b", pts, region.P, pts).reshape(A.shape)
    draw_region(ax, axes, V <= region.c2, label=f"core $V_P \\leq {region.c2:.4g}$, $u = Kx$", colors="r",
                linestyles="--")
    inside = region.contains(pts)[0]
    draw_region(ax, axes, inside.reshape(A.shape), label="certified region R", colors="g", linewidths=1.8)
    if inside.any():
        starts = pts[inside][np.linspace(0, inside.sum() - 1, trajectories).astype(int)]
        paths = closed_loop(system, kappa, starts, steps, record=True)["states"]
        ax.plot(paths[:, :, dims[0]], paths[:, :, dims[1]], "k-", lw=0.7)
        ax.plot(starts[:, dims[0]], starts[:, dims[1]], "ko", ms=2.5)
    ax.plot([], [], "k-", lw=0.7, label="closed loop, the certificate's feedback")
    label_axes(ax, system, dims)
    U = ", ".join(f"${_tex(u).strip('$')} \\in [{lo:g}, {hi:g}]$" for u, lo, hi in system.inputs)
    rest = [f"{_tex(system.states[d]).strip('$')} = 0" for d in range(system.n) if d not in dims]
    ax.set_title(f"{system.name}: {U}" + (f", slice ${', '.join(rest)}$" if rest else ""), fontsize=9)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    return ax


def draw_network(ax, cascade, i: int, res: int = 151, steps: int = 4000):
    """Block i's plane through the origin of the other blocks, for a network certificate
    (`safedoa.certificates.cascade`): the obstacles, the network's true safe DOA on the plane
    (simulation), the certified region on it, and the block's set for the widest neighbour
    boxes that leave one, at its lowest level (the worst case the region starts from)."""
    from .montecarlo import in_safe_doa

    system, dims = cascade.system, tuple(cascade.net.blocks[i])
    if len(dims) != 2:
        raise ValueError(f"draw_network draws blocks of 2 states; block {i + 1} has {len(dims)}")
    A, B, pts = _mesh(system, dims, res)
    axes = [A[:, 0], B[0]]
    truth = in_safe_doa(system, *cascade.core_quadratic(), pts, steps).reshape(A.shape)
    draw_obstacles(ax, system, dims)
    draw_region(ax, axes, truth, "true safe DOA", colors="k", linestyles="--")
    draw_region(ax, axes, cascade.member(pts).reshape(A.shape), "certified region", fill="tab:green",
                colors="tab:green")
    for a, b in sorted(np.ndindex(cascade.L + 1, cascade.L + 1), key=lambda ab: (ab[1], ab[0])):
        own = cascade.contains(i, a, b, pts[:, list(dims)]).reshape(A.shape)
        if own.any():  # the widest neighbour boxes that leave the block a set, at its lowest level
            draw_region(ax, axes, own, f"block set at level {a}, neighbours in $\\sigma^{b}$ X", colors="tab:red")
            break
    label_axes(ax, system, dims)
    ax.legend(fontsize=7, loc="lower left")
    return ax


def draw_surface(ax, system: System, W, dims=(0, 1), res: int = 60, level=None):
    """W_N over the plane of `dims` (a 3-D Axes), with the level `level` drawn at its height."""
    A, B, pts = _mesh(system, dims, res)
    with torch.no_grad():
        Z = W(torch.from_numpy(pts)).numpy().reshape(A.shape)
    ax.plot_surface(A, B, Z, cmap="viridis", linewidth=0, antialiased=True, alpha=0.9)
    if level is not None:
        ax.contour(A, B, Z, levels=[level], colors="b", offset=level)
    ax.set_xlabel(_tex(system.states[dims[0]]))
    ax.set_ylabel(_tex(system.states[dims[1]]))
    ax.set_zlabel("$W_N$")
    return ax


def certificate_figure(cert, grid: int = 201, doa=None, folder=None, model=None, given=None):
    """The paper-style figure of a certificate (CERT.json path or dict), of the system its
    statement states: W_N surface, and the phase plane(s) with obstacles, true safe DOA,
    quadratic and neural ROAs. `doa`: the true safe DOA of a 2-D system on `grid`
    (`values.GridDOA`), where it is simulated already; `folder`: where the true safe DOA on
    the slices of a larger system is kept (`slice_doa`); `model`, `given`: as for
    `region.load_region`."""
    import matplotlib.pyplot as plt

    from ..certificates.region import load_region

    region = load_region(cert, model=model, given=given)
    source, (cert, system, P, mlp) = cert, (region.cert, region.system, region.P, region.mlp)
    w2 = cert["w2"] if cert.get("verified") else None
    planes = [(0, 1)] if system.n == 2 else [(0, 1), (2, 3)][: max(1, system.n // 2)]
    if system.inputs:  # a controlled certificate: R, its feedback and the reference estimate of N
        from ..certificates.control import Controller
        from ..truth.control import reference_region

        kappa = Controller.load(source, model=model, given=given)
        planes = [(0, 1), (1, 2)] if system.n == 3 else planes
        ref = reference_region(system, min(grid, 201 if system.n == 2 else 101))  # one for all the slices
        fig, axs = plt.subplots(1, len(planes), figsize=(5.8 * len(planes), 5.2), squeeze=False)
        for ax, dims in zip(axs[0], planes):
            draw_controlled(ax, region, kappa, min(grid, 201), reference=ref, dims=dims)
        fig.tight_layout()
        return fig
    if mlp is None or system.disturbances:  # no network, or a robust certificate: the phase plane(s) alone
        fig, axs = plt.subplots(1, len(planes), figsize=(5.6 * len(planes), 4.8), squeeze=False)
        contains = lambda x: region.contains(x)[0]  # noqa: E731
        for ax, dims in zip(axs[0], planes):
            if system.disturbances:
                draw_robust(ax, system, contains, P, cert["c2_quadratic"], dims, min(grid, 121), W=mlp, w2=w2)
            else:
                draw_certificate(ax, system, None, P, cert["c2_quadratic"], None, None, dims, grid, cells=region.cells,
                                 folder=folder, lyapunov=(region.lyapunov, region.level))
        fig.tight_layout()
        return fig
    fig = plt.figure(figsize=(5.2 * (len(planes) + 1), 4.6))
    ax = fig.add_subplot(1, len(planes) + 1, 1, projection="3d")
    draw_surface(ax, system, mlp, planes[0], level=w2)
    ax.set_title(f"$W_N$ ({system.name})", fontsize=10)
    for i, dims in enumerate(planes):
        draw_certificate(fig.add_subplot(1, len(planes) + 1, i + 2), system, mlp, P, cert["c2"], cert["w1"], w2, dims,
                         grid, doa=None if doa is None or system.n != 2 else (doa.axes, doa.inside), cells=region.cells,
                         folder=folder, lyapunov=(region.lyapunov, region.level))
    fig.tight_layout()
    return fig


def value_iteration_figure(system: System, runs: dict, doa):
    """Value iteration of the Zubov equation (`values.value_iteration`, one run per constant
    start in `runs`): left, the change per iteration; right, the first run's fixed point w
    with {w < 0.999} against the true safe DOA (`doa`, a `values.GridDOA`)."""
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    for w0, vi in runs.items():
        axs[0].semilogy(vi.changes, label=f"start $w \\equiv {w0}$")
    axs[0].set_xlabel("iteration")
    axs[0].set_ylabel(r"$\sup |w_{k+1} - w_k|$")
    axs[0].legend()
    vi = next(iter(runs.values()))
    draw_field(axs[1], vi.axes, vi.W, levels=np.linspace(0, 1, 21), label="fixed point $w$")
    draw_region(axs[1], doa.axes, doa.inside, label="true safe DOA (simulation)", **TRUE_DOA)
    draw_region(axs[1], vi.axes, vi.W < 0.999, label="$\\{w < 0.999\\}$", colors="w", linestyles="--")
    draw_obstacles(axs[1], system)
    label_axes(axs[1], system)
    axs[1].legend(loc="lower left", fontsize=8)
    return fig


def residual_figure(system: System, mlp, settings, doa):
    """The trained W_N and the log10 of its Zubov residual of (1) on the grid of `doa`, with
    the true safe DOA and the obstacles."""
    import matplotlib.pyplot as plt

    from ..learning.learner import value_functions, zubov_residual
    from ..truth.values import grid_points

    x = torch.from_numpy(grid_points(doa.axes))
    with torch.no_grad():
        net = mlp.module()
        r = zubov_residual(net, x, system.f_torch(x), value_functions(system, settings).xi(x)).abs().numpy()
        w = net(x)[:, 0].numpy()
    shape = doa.inside.shape
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.3), constrained_layout=True)
    draw_field(axs[0], doa.axes, w.reshape(shape), levels=np.linspace(-0.05, 1.1, 24), label="$W_N$")
    draw_field(axs[1], doa.axes, np.log10(r.reshape(shape) + 1e-12), label=r"$\log_{10}$ |residual of (1)|")
    for ax in axs:
        draw_region(ax, doa.axes, doa.inside, label="true safe DOA", **TRUE_DOA)
        draw_obstacles(ax, system)
        label_axes(ax, system)
    axs[0].legend(loc="lower left", fontsize=8)
    return fig


def conditions_figure(system: System, mlp, P, levels: dict, res: int = 201):
    """The conditions of the Proposition at `levels` (`certificate.find_levels(...).summary()`):
    left, the sets of (a) and (b) with the obstacles (`draw_certificate`); right, the
    decrease W_N(f(x)) - W_N(x) on the shell w1 <= W_N <= w2 of (c), and the counterexample
    that stops w2."""
    import matplotlib.pyplot as plt

    lv = levels
    fig, axs = plt.subplots(1, 2, figsize=(11.5, 4.8), constrained_layout=True)
    draw_certificate(axs[0], system, mlp, P, lv["c2"], lv["w1"], lv["w2"], res=res)
    A, B, pts = _mesh(system, (0, 1), res)
    with torch.no_grad():
        X = torch.from_numpy(pts)
        W = mlp(X).numpy().reshape(A.shape)
        dW = (mlp(system.f_torch(X)) - mlp(X)).numpy().reshape(A.shape)
    shell = (W >= lv["w1"]) & (W <= lv["w2"])
    draw_field(axs[1], [A[:, 0], B[0]], np.where(shell, dW, np.nan), levels=20, cmap="coolwarm",
               label="$W_N(f(x)) - W_N(x)$ on the shell")
    draw_obstacles(axs[1], system)
    c = lv["searches"]["c"]["counterexample"]
    if c is not None:
        axs[1].plot(*c[:2], "k*", ms=12, label="counterexample above $w_2$")
        axs[1].legend(loc="lower left", fontsize=8)
    label_axes(axs[1], system)
    return fig
