"""Rigorous bounds of W_N(x), W_N(f(x)) and W_N(f(x)) - W_N(x) over batches of boxes.

These are bounded functions for the verifier (same interface as `bounds.SymbolicFunction`:
`fn(x)`, `fn.point(x)`, `fn.bounds(lo, hi)`, `fn.bounds_and_widths(lo, hi)`). Each enclosure
is the intersection of

- the natural interval extension: the network evaluated on a box in centre-radius interval
  arithmetic (for W_N(f(x)), on a rigorous enclosure of f over the box);
- the mean-value form F(c) + G . [x - c] with G an interval enclosure of the gradient,
  obtained by back-propagating interval bounds of tanh' = 1 - tanh^2 through the layers and,
  for the composition, multiplied by the interval Jacobian of f. For the difference
  W_N(f(x)) - W_N(x) the gradient is taken of the difference, so the two terms cancel;
- optionally, CROWN linear bounds of the network on its input box (for W_N(x), and for W_N
  over the enclosure of f(x)): `crown_tanh` (default; parallel linear bounds of each tanh,
  one back-substitution per layer; measured 5 to 6 times faster than bound-propagation's on
  the paper's networks, and tighter on average) or the `bound-propagation` package's;
- for the difference, as its tight stage: the mean-value form with the gradient enclosed
  by `segment_gradient` (the Hessian of W_N on the segment [x, f(x)] times d = f(x) - x),
  whose width is of the size of d instead of the box width times the Hessian (measured
  on the 4-D network: decrease proven on boxes twice as wide, local (c) problems 12 to 18
  times faster; benchmarks/decrease.py).

Rounding. Interval arithmetic here is rounded outward: an affine layer y = W x + b of fan-in
k adds (k + 3) u (|W| |x| + |b| + radius) to the radius (u = 2^-53, Higham's bound for inner
products, with room for the rounding of the bound itself), tanh and tanh' are widened by
1e-15 relative and 4e-15 absolute (tanh'' too); centre-radius products and sums of the
derivative enclosures are widened by their float64 error bounds (`_cmul`, `_csum`). CROWN
runs in float64 without directed rounding, so its bounds are widened: ours by CROWN_REL
(1 + the magnitude of the summed terms), see `crown_tanh`; bound-propagation's by
CROWN_MARGIN = 1e-9 (1 + |bound|), many orders above
the float64 error of these networks (about 1e-13 for 2 x 50 tanh layers with weights of
order 10).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import sympy as sp
import torch

from ..base.rounding import ulp
from ..problem.symbolic import FLOAT, TORCH, evaluate
from .bounds import REL, Interval, SymbolicFunction, interval_extension
from .network import MLP

U = 2.0**-53
CROWN_MARGIN = 1e-9  # bound-propagation's CROWN: widened by CROWN_MARGIN (1 + |bound|)
CROWN_REL = 1e-12  # our CROWN (crown_tanh): widened by CROWN_REL (1 + magnitude of the terms)


def _up(r):
    return torch.nextafter(r, torch.full_like(r, math.inf))


def _cr(lo, hi):
    """Centre-radius form of [lo, hi] with [lo, hi] inside [c - r, c + r]."""
    c = (lo + hi) / 2
    return c, _up(torch.maximum(hi - c, c - lo))


def _lohi(c, r):
    return ulp(c - r, c + r)


def _matmul(c, r, W, b=None):
    """Interval [c - r, c + r] (batch, k) times W^T (k, m), plus b; rounded outward."""
    Wa = W.abs()
    zc = c @ W.T
    zr = r @ Wa.T
    mag = c.abs() @ Wa.T + zr
    if b is not None:
        zc = zc + b
        mag = mag + b.abs()
    k = W.shape[1] + 3
    return zc, _up(zr + k * U * mag * (1 + 8 * U) + 1e-300)


def _tanh(lo, hi):
    tl, th = torch.tanh(lo), torch.tanh(hi)
    return tl - (tl.abs() * REL + 4e-15), th + (th.abs() * REL + 4e-15)


def _dtanh(lo, hi):
    """Enclosure of tanh'(z) = 1 - tanh(z)^2 for z in [lo, hi]."""
    far = torch.maximum(lo.abs(), hi.abs())
    near = torch.where((lo < 0) & (hi > 0), torch.zeros_like(lo), torch.minimum(lo.abs(), hi.abs()))
    dlo = 1 - torch.tanh(far) ** 2 - 4e-15
    dhi = 1 - torch.tanh(near) ** 2 + 4e-15
    return dlo.clamp(min=0), dhi.clamp(max=1)


def _imul(al, ah, bl, bh):
    """Elementwise interval product, rounded outward."""
    p = torch.stack([al * bl, al * bh, ah * bl, ah * bh])
    return ulp(p.amin(0), p.amax(0))


@dataclass(frozen=True, eq=False)
class _Tensors:
    """The network's weights as float64 tensors (made once)."""

    W: tuple
    b: tuple

    @classmethod
    def of(cls, mlp: MLP, device="cpu"):
        return cls(tuple(torch.from_numpy(W).to(device) for W in mlp.weights),
                   tuple(torch.from_numpy(b).to(device) for b in mlp.biases))


def network_interval(T: _Tensors, lo, hi, gradient: bool = True):
    """Enclosures of W_N over boxes (lo, hi each (B, n)) and, if asked, of its gradient.

    Returns (L, U, G_lo, G_hi) with G of shape (B, n) (None without `gradient`)."""
    c, r = _cr(lo, hi)
    slopes = []
    for l in range(len(T.W)):
        zc, zr = _matmul(c, r, T.W[l], T.b[l])
        if l == len(T.W) - 1:
            break
        zl, zh = _lohi(zc, zr)
        if gradient:
            slopes.append(_dtanh(zl, zh))
        c, r = _cr(*_tanh(zl, zh))
    L, Up = _lohi(zc[:, 0], zr[:, 0])
    if not gradient:
        return L, Up, None, None
    gc = T.W[-1][0].expand(lo.shape[0], -1)
    gr = torch.zeros_like(gc)
    for l in range(len(T.W) - 2, -1, -1):
        gl, gh = _imul(*_lohi(gc, gr), *slopes[l])
        gc, gr = _matmul(*_cr(gl, gh), T.W[l].T)
    return L, Up, *_lohi(gc, gr)


def _tanh_relaxation(l, u):
    """Parallel linear bounds of tanh on [l, u]: a z + cl <= tanh(z) <= a z + cu.

    a is the chord slope (tanh'(l) when the interval is a point); cl and cu are the exact
    minimum and maximum of tanh(z) - a z over [l, u], taken among the end points and the
    critical points z = +-atanh(sqrt(1 - a)) inside [l, u] (tanh'(z) = a), widened for
    rounding. Valid for any a, so the float64 slope needs no care."""
    tl, tu = torch.tanh(l), torch.tanh(u)
    d = u - l
    a = torch.where(d > 1e-12, (tu - tl) / d.clamp(min=1e-300), 1 - tl * tl).clamp(0.0, 1.0)
    cands = [tl - a * l, tu - a * u]
    zs = torch.atanh(torch.sqrt(1 - a).clamp(max=1 - 1e-16))
    for z in (zs, -zs):
        inside = (z > l) & (z < u)
        val = torch.tanh(z) - a * z
        cands += [torch.where(inside, val, cands[0])]
    c = torch.stack(cands)
    mag = 1 + torch.maximum(l.abs(), u.abs())
    return a, c.amin(0) - 8e-15 * mag, c.amax(0) + 8e-15 * mag


def crown_tanh(T: _Tensors, lo, hi, chunk: int = 2048, preactivations: bool = False):
    """CROWN bounds of a tanh network over boxes (lo, hi each (B, n)): every tanh replaced
    by its linear bounds (`_tanh_relaxation`), back-substituted to the input box, for the
    output and, layer by layer, for every pre-activation (each intersected with its
    interval bound before its tanh is relaxed). With parallel relaxations the lower and
    upper back-substitutions share one coefficient matrix.

    Rounding: float64, widened by CROWN_REL * (1 + mag), where mag bounds the sum of the
    absolute values of every term (carried by the same chain in absolute values); the
    float64 error of such sums is at most (fan-in + 2) u mag per layer (Higham), about
    2e-14 mag for three layers of fan-in 50, 50 times below CROWN_REL.

    With `preactivations`, also returns the list of (zl, zu), the bounds of the
    pre-activations of every hidden layer (as used for its relaxation)."""
    if lo.shape[0] > chunk:
        parts = [crown_tanh(T, lo[i:i + chunk], hi[i:i + chunk], chunk, preactivations)
                 for i in range(0, lo.shape[0], chunk)]
        out = torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
        if not preactivations:
            return out
        return *out, [tuple(torch.cat([p[2][k][i] for p in parts]) for i in (0, 1)) for k in range(len(parts[0][2]))]
    B = lo.shape[0]
    c, r = (lo + hi) / 2, (hi - lo) / 2
    xmag = c.abs() + r
    ic, ir = _cr(lo, hi)
    relax, pre = [], []  # per hidden layer: (a, cl, cu) and (zl, zu), each (B, n_k)
    for k in range(len(T.W)):
        # z_k = lam h + mid +- rad (h = h_{k-1}, then z_{k-2}, ..., x); lam stays one matrix
        # for all boxes until a slope multiplies it
        lam, lam_abs = T.W[k], T.W[k].abs()
        mid, rad, mag = T.b[k].expand(B, -1), 0.0, T.b[k].abs()
        for j in range(k - 1, -1, -1):
            a, cl, cu = relax[j]
            mid = mid + _apply(lam, (cu + cl) / 2)
            rad = rad + _apply(lam.abs(), (cu - cl) / 2)
            mag = mag + _apply(lam_abs, torch.maximum(cl.abs(), cu.abs()))
            lam, lam_abs = lam * a[:, None, :], lam_abs * a[:, None, :]  # coefficients of z_j
            mid = mid + lam @ T.b[j]
            mag = mag + lam_abs @ T.b[j].abs()
            lam, lam_abs = lam @ T.W[j], lam_abs @ T.W[j].abs()
        mid = mid + _apply(lam, c)
        rad = rad + _apply(lam.abs(), r)
        margin = CROWN_REL * (1 + mag + _apply(lam_abs, xmag))
        zl, zu = mid - rad - margin, mid + rad + margin
        il, iu = _lohi(*_matmul(ic, ir, T.W[k], T.b[k]))  # the interval bound of the same z_k
        zl, zu = torch.maximum(zl, il), torch.minimum(zu, iu)
        if k == len(T.W) - 1:
            return (zl[:, 0], zu[:, 0], pre) if preactivations else (zl[:, 0], zu[:, 0])
        pre.append((zl, zu))
        relax.append(_tanh_relaxation(zl, zu))
        ic, ir = _cr(*_tanh(zl, zu))


def _apply(M, v):
    """M v per box: M (m, n) for every box, or (B, m, n); v (B, n)."""
    return v @ M.T if M.dim() == 2 else (M @ v[..., None])[..., 0]


def _ddtanh(lo, hi):
    """Enclosure of tanh''(z) = -2 tanh(z) (1 - tanh(z)^2) for z in [lo, hi]: its extremes
    lie among the end points and the critical points +-atanh(1/sqrt(3)) inside."""
    q = lambda z: -2 * torch.tanh(z) * (1 - torch.tanh(z) ** 2)  # noqa: E731
    ql, qh = torch.minimum(q(lo), q(hi)), torch.maximum(q(lo), q(hi))
    zs = math.atanh(1 / math.sqrt(3))
    for z in (zs, -zs):
        inside = (lo < z) & (hi > z)
        v = q(torch.tensor(z, dtype=lo.dtype, device=lo.device))
        ql, qh = torch.where(inside, torch.minimum(ql, v), ql), torch.where(inside, torch.maximum(qh, v), qh)
    return ql - (ql.abs() * REL + 4e-15), qh + (qh.abs() * REL + 4e-15)


def _cmul(xc, xr, yc, yr):
    """Centre-radius product of intervals (broadcasting), rounded outward."""
    c = xc * yc
    return c, _up((xc.abs() * yr + xr * yc.abs() + xr * yr) * (1 + 8 * U) + 2 * U * c.abs() + 1e-300)


def _csum(c, r, dim):
    """Centre-radius sum of intervals along `dim`, rounded outward."""
    k = c.shape[dim] + 2
    return c.sum(dim), _up((r.sum(dim) + k * U * c.abs().sum(dim)) * (1 + k * U) + 1e-300)


def _lin(c, r, W):
    """W applied along dim 1 of a centre-radius tensor (B, k, ...) -> (B, m, ...), rounded."""
    zc, zr = _matmul(c.movedim(1, -1), r.movedim(1, -1), W)
    return zc.movedim(-1, 1), zr.movedim(-1, 1)


def network_derivatives(T: _Tensors, lo, hi, pre, hessian: bool = True):
    """Enclosures of the gradient (B, n) and, if asked, the Hessian (B, n, n) of W_N over
    boxes, in centre-radius form, by forward-mode differentiation in interval arithmetic:

        z = W a + b:  Dz = W Da,  D2z = W D2a;
        a = tanh(z):  Da = tanh'(z) Dz,  D2a = tanh''(z) Dz Dz^T + tanh'(z) D2z,

    with tanh' and tanh'' enclosed on `pre`, the bounds of every hidden pre-activation on
    the boxes (from `crown_tanh(..., preactivations=True)`: far tighter than interval
    ones after the first layer). Returns (gc, gr, Hc, Hr); Hc, Hr are None without `hessian`."""
    B, n = lo.shape
    Jc = torch.eye(n, dtype=lo.dtype, device=lo.device).expand(B, n, n)
    Jr = torch.zeros(B, n, n, dtype=lo.dtype, device=lo.device)
    Hc = Hr = torch.zeros(B, n, n, n, dtype=lo.dtype, device=lo.device) if hessian else None
    for k, W in enumerate(T.W):
        Jc, Jr = _lin(Jc, Jr, W)
        if hessian:
            Hc, Hr = _lin(Hc, Hr, W)
        if k == len(T.W) - 1:
            return Jc[:, 0], Jr[:, 0], *((Hc[:, 0], Hr[:, 0]) if hessian else (None, None))
        sc, sr = _cr(*_dtanh(*pre[k]))
        if hessian:
            qc, qr = _cr(*_ddtanh(*pre[k]))
            oc, orr = _cmul(Jc[..., :, None], Jr[..., :, None], Jc[..., None, :], Jr[..., None, :])
            h1 = _cmul(qc[..., None, None], qr[..., None, None], oc, orr)
            h2 = _cmul(sc[..., None, None], sr[..., None, None], Hc, Hr)
            Hc, Hr = h1[0] + h2[0], _up((h1[1] + h2[1]) * (1 + 4 * U) + 4 * U * (h1[0].abs() + h2[0].abs()))
        Jc, Jr = _cmul(sc[..., None], sr[..., None], Jc, Jr)


def segment_gradient(T: _Tensors, lo, hi, yl, yh, d, Dd, chunk: int = 2048):
    """Enclosure of the gradient of D(x) = W_N(f(x)) - W_N(x) over boxes [lo, hi] that keeps
    the cancellation of the two terms. With f(x) = x + d(x) (d small: f is a time step),

        grad D(x) = Dd(x)^T grad W_N(f(x)) + (grad W_N(f(x)) - grad W_N(x))
                  in Dd(B)^T [grad W_N(Y)] + [Hess W_N(H)] d(B),

    where Y = [yl, yh] encloses f(B), H is the hull of B and Y (it holds the segment from
    x to f(x), on which the mean-value theorem puts the integral of the Hessian) and d(B),
    Dd(B) are interval extensions (`Interval`s) of d = f - x and its Jacobian (Dd[j][i] =
    d d_j / d x_i). Both terms are of the size of d, not of the gradients themselves; the
    first-order enclosure (gradient of each term alone) is of the size of the Hessian times
    the box width. Returns (lo, hi) of the gradient, (B, n) each."""
    n = lo.shape[1]
    if lo.shape[0] > chunk:  # the Hessians take (B, 50, n, n) tensors: keep them small
        part = lambda e, a: Interval(e.lo[a:a + chunk], e.hi[a:a + chunk])  # noqa: E731
        parts = [segment_gradient(T, lo[a:a + chunk], hi[a:a + chunk], yl[a:a + chunk], yh[a:a + chunk],
                                  [part(e, a) for e in d], [[part(e, a) for e in row] for row in Dd], chunk)
                 for a in range(0, lo.shape[0], chunk)]
        return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
    gYc, gYr, _, _ = network_derivatives(T, yl, yh, crown_tanh(T, yl, yh, preactivations=True)[2], hessian=False)
    Hl, Hh = torch.minimum(lo, yl), torch.maximum(hi, yh)
    _, _, HHc, HHr = network_derivatives(T, Hl, Hh, crown_tanh(T, Hl, Hh, preactivations=True)[2])
    dc, dr = _cr(torch.stack([e.lo for e in d], 1), torch.stack([e.hi for e in d], 1))
    Ddc, Ddr = (_cr(torch.stack([Dd[j][i].lo for j in range(n) for i in range(n)], 1),
                    torch.stack([Dd[j][i].hi for j in range(n) for i in range(n)], 1)))
    t1 = _csum(*_cmul(Ddc.view(-1, n, n), Ddr.view(-1, n, n), gYc[:, :, None], gYr[:, :, None]), 1)
    t2 = _csum(*_cmul(HHc, HHr, dc[:, None, :], dr[:, None, :]), 2)
    c, r = _csum(torch.stack([t1[0], t2[0]]), torch.stack([t1[1], t2[1]]), 0)
    return _lohi(c, r)


def crown_bounds(module, lo, hi):
    """CROWN bounds of a torch network over boxes, from `bound-propagation`, widened by
    CROWN_MARGIN (1 + |bound|) for float64 rounding."""
    from bound_propagation import HyperRectangle

    with torch.no_grad():
        b = module.crown(HyperRectangle(lo, hi)).concretize()
    L, Up = b.lower[:, 0], b.upper[:, 0]
    return L - CROWN_MARGIN * (1 + L.abs()), Up + CROWN_MARGIN * (1 + Up.abs())


CROWN_KINDS = (True, False, None, "bound-propagation")  # True: crown_tanh (ours)


@dataclass(frozen=True, eq=False)
class NetworkFunction:
    """One of the scalar functions of the neural certificate (Section X-B):

    kind "W":  W_N(x);   kind "Wf": W_N(f(x));   kind "dW": W_N(f(x)) - W_N(x).

    `f` (a list of sympy expressions in `states`) is needed for "Wf" and "dW". `crown`:
    True for our CROWN (`crown_tanh`), "bound-propagation" for that package's, False for
    interval and mean-value bounds only. For "dW" any CROWN setting enables the tight stage
    `segment_gradient` (on our CROWN's pre-activation bounds), never CROWN on each term.

    `theta`: disturbance symbols of f (x+ = f(x, theta)). The boxes are then boxes of
    X x Theta (the states' columns first): W_N reads the x columns, f all of them, and the
    mean-value form spans both (W_N(x) does not depend on theta). The segment stage is not
    used there (its segment [x, f(x, theta)] would need theta's part of the Hessian's chain).
    """

    mlp: MLP
    kind: str = "W"
    states: tuple = ()
    f: tuple = ()
    crown: bool = True
    name: str = ""
    theta: tuple = ()
    _T: dict = field(init=False, repr=False)  # device -> the weights as tensors there
    _f: tuple = field(init=False, repr=False)
    _Df: tuple = field(init=False, repr=False)
    _d: tuple = field(init=False, repr=False)  # d = f - x and its Jacobian (segment_gradient)
    _Dd: tuple = field(init=False, repr=False)
    _bound_module: object = field(init=False, repr=False)

    def __post_init__(self):
        if self.kind not in ("W", "Wf", "dW"):
            raise ValueError(f"kind must be 'W', 'Wf' or 'dW', got {self.kind!r}")
        object.__setattr__(self, "states", tuple(self.states))
        object.__setattr__(self, "theta", tuple(self.theta))
        object.__setattr__(self, "f", tuple(sp.sympify(e) for e in self.f))
        axes = self.axes
        if self.kind != "W" and len(self.f) != self.mlp.n:
            raise ValueError(f"{self.kind} needs f with {self.mlp.n} components, got {len(self.f)}")
        object.__setattr__(self, "_T", {})
        object.__setattr__(self, "_f", tuple(SymbolicFunction(e, axes, f"f{i}") for i, e in enumerate(self.f)))
        object.__setattr__(self, "_Df", tuple(tuple(sp.diff(e, s) for s in axes) for e in self.f))
        d = tuple(sp.expand(e - s) for e, s in zip(self.f, self.states))
        object.__setattr__(self, "_d", d)
        object.__setattr__(self, "_Dd", tuple(tuple(sp.diff(e, s) for s in self.states) for e in d))
        if self.crown not in CROWN_KINDS:
            raise ValueError(f"crown must be one of {CROWN_KINDS}, got {self.crown!r}")
        bm = None
        if self.crown == "bound-propagation":
            from bound_propagation import BoundModelFactory

            bm = BoundModelFactory().build(self.mlp.module())
        object.__setattr__(self, "_bound_module", bm)

    @property
    def axes(self) -> tuple:
        """A box's columns: the states, then the disturbances."""
        return (*self.states, *self.theta)

    def _tensors(self, x) -> _Tensors:
        key = str(x.device)
        if key not in self._T:
            self._T[key] = _Tensors.of(self.mlp, x.device)
        return self._T[key]

    # plain evaluations -------------------------------------------------------------------
    def _fx(self, x):
        env = {s: x[:, i] for i, s in enumerate(self.axes)}
        return torch.stack(evaluate(list(self.f), env, TORCH, like=x[:, 0]), 1)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        n = self.mlp.n
        if self.kind == "W":
            return self.mlp(x[:, :n])
        wf = self.mlp(self._fx(x))
        return wf if self.kind == "Wf" else wf - self.mlp(x[:, :n])

    def point(self, x) -> float:
        x, n = [float(v) for v in x], self.mlp.n
        if self.kind == "W":
            return self.mlp.point(x[:n])
        env = dict(zip(self.axes, x))
        fx = [float(evaluate(e, env, FLOAT)) for e in self.f]
        wf = self.mlp.point(fx)
        return wf if self.kind == "Wf" else wf - self.mlp.point(x[:n])

    # enclosures --------------------------------------------------------------------------
    def bounds(self, lo, hi, tight: bool = False):
        L, U, _ = self.bounds_and_widths(lo, hi, tight)
        return L, U

    def _net(self, lo, hi, tight, gradient=True):
        """Network enclosure on boxes, CROWN intersected in when `tight` (and enabled)."""
        L, Up, gl, gh = network_interval(self._tensors(lo), lo, hi, gradient)
        if tight and self.has_tight:
            cl, cu = crown_bounds(self._bound_module, lo, hi) if self._bound_module is not None \
                else crown_tanh(self._tensors(lo), lo, hi)
            L, Up = torch.maximum(L, cl), torch.minimum(Up, cu)
        return L, Up, gl, gh

    def _f_box(self, lo, hi):
        enc = [fi.bounds(lo, hi) for fi in self._f]
        return torch.stack([e[0] for e in enc], 1), torch.stack([e[1] for e in enc], 1)

    @property
    def has_tight(self) -> bool:
        """Whether `tight=True` adds anything (the verifier asks for it on undecided boxes)."""
        return self.crown not in (False, None)

    def bounds_and_widths(self, lo, hi, tight: bool = False):
        """(L, U, widths); `tight` adds the CROWN bounds (about ten times the cost); for
        "dW", it intersects the gradient of the difference with `segment_gradient`."""
        c = (lo + hi) / 2
        _, r = _cr(lo, hi)
        n, m = self.mlp.n, lo.shape[1]  # m = n + the disturbances' columns
        pad = lambda g: g if m == n else torch.cat([g, torch.zeros(len(g), m - n, dtype=g.dtype, device=g.device)], 1)  # noqa: E731
        if self.kind == "W":
            L, Up, gl, gh = self._net(lo[:, :n], hi[:, :n], tight)
            gl, gh = pad(gl), pad(gh)
            cL, cU, _, _ = network_interval(self._tensors(c), c[:, :n], c[:, :n], gradient=False)
        else:
            yl, yh = self._f_box(lo, hi)
            fL, fU, wgl, wgh = self._net(yl, yh, tight and self.kind == "Wf")
            # chain rule: grad W_N(f(x)) = grad W_N(f(x)) Df(x), all as intervals
            Df = interval_extension([d for row in self._Df for d in row], self.axes, lo, hi)
            gl = torch.zeros_like(lo)
            gh = torch.zeros_like(lo)
            for i in range(m):  # d/dx_i = sum_j dW/dy_j * df_j/dx_i (x_i a state or a disturbance)
                for j in range(n):
                    e = Df[j * m + i]
                    pl, ph = _imul(wgl[:, j], wgh[:, j], e.lo, e.hi)
                    gl, gh = _add_col(gl, gh, i, pl, ph)
            fcl, fch = self._f_box(c, c)
            cL, cU, _, _ = network_interval(self._tensors(c), fcl, fch, gradient=False)
            L, Up = fL, fU
            if self.kind == "dW":
                wL, wU, xgl, xgh = self._net(lo[:, :n], hi[:, :n], False)
                L, Up = _sub(fL, fU, wL, wU)
                gl, gh = _sub(gl, gh, pad(xgl), pad(xgh))
                if tight and self.has_tight and not self.theta:
                    d = [interval_extension(e, self.states, lo, hi) for e in self._d]
                    Dd = [interval_extension(list(row), self.states, lo, hi) for row in self._Dd]
                    sl, sh = segment_gradient(self._tensors(lo), lo, hi, yl, yh, d, Dd)
                    gl, gh = torch.maximum(gl, sl), torch.minimum(gh, sh)
                pL, pU, _, _ = network_interval(self._tensors(c), c[:, :n], c[:, :n], gradient=False)
                cL, cU = _sub(cL, cU, pL, pU)
        # mean-value form: F(c) + sum_i G_i [-r_i, r_i]
        spread = torch.maximum(gl.abs(), gh.abs()) * r
        widths = 2 * spread
        s = _up(spread.sum(1) * (1 + 4 * lo.shape[1] * U))
        mL, mU = ulp(cL - s, cU + s)
        return torch.maximum(L, mL), torch.minimum(Up, mU), widths


def _add_col(gl, gh, i, pl, ph):
    gl, gh = gl.clone(), gh.clone()
    gl[:, i], gh[:, i] = ulp(gl[:, i] + pl, gh[:, i] + ph)
    return gl, gh


def _sub(al, ah, bl, bh):
    """[al, ah] - [bl, bh], rounded outward."""
    return ulp(al - bh, ah - bl)
