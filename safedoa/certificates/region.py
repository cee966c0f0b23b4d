"""The certified region of a certificate file, as a set: which points it contains.

A certificate (CERT.json) certifies the union of
- the quadratic ROA {V_P(x) <= c2_quadratic} (Section X-A);
- the neural ROA {x in X : W_N(x) <= w2}, when its conditions are verified (shell or paper form);
- the Lyapunov core {x in X : L(x) <= level}, when it has one (`safedoa.certificates.lyapunov`);
- the grown cells, when it has them (`safedoa.certificates.grow`).

`Region.contains` evaluates V_P and W_N in plain float64 at the points, so that scripts can run
their own Monte Carlo checks on any certificate (`safedoa member CERT.json POINTS.npy`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

PARTS = ("quadratic", "neural", "Lyapunov", "grown cell")


@dataclass
class Region:
    system: object
    P: np.ndarray
    c2: float
    mlp: object = None
    w2: float = -math.inf
    cells: object = None  # grow.Cells
    cert: dict | None = None  # the certificate it was loaded from
    lyapunov: object = None  # the sympy expression L of a certified core {x in X : L <= level}
    level: float = -math.inf

    def parts(self, x) -> dict:
        """Per part, a mask of the points x (k, n) it contains."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.system.n:
            raise ValueError(f"points must be an array of shape (k, {self.system.n}), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("points must be finite")
        out = {"quadratic": np.einsum("bi,ij,bj->b", x, self.P, x) <= self.c2}
        inX = np.all((x >= self.system.lo) & (x <= self.system.hi), 1)
        if self.mlp is not None and math.isfinite(self.w2):
            with torch.no_grad():
                out["neural"] = inX & (self.mlp(torch.from_numpy(x)).numpy() <= self.w2)
        if self.lyapunov is not None and math.isfinite(self.level):
            from ..enclosures.bounds import SymbolicFunction

            L = SymbolicFunction(self.lyapunov, self.system.states)
            with torch.no_grad():
                out["Lyapunov"] = inX & (L(torch.from_numpy(x)).numpy() <= self.level)
        if self.cells is not None:
            out["grown cell"] = self.cells.contains(x)
        return out

    def core(self):
        """The certified core the cells grew from, as a `grow.Core`."""
        from .grow import Core

        return Core(self.P, self.c2, self.mlp, self.w2, self.lyapunov, self.level)

    def contains(self, x) -> tuple[np.ndarray, list]:
        """(mask of the points in the region, the first part containing each, or "")."""
        parts = self.parts(x)
        inside = np.zeros(len(np.asarray(x)), bool)
        which = [""] * len(inside)
        for name, m in parts.items():
            for i in np.nonzero(m & ~inside)[0]:
                which[i] = name
            inside |= m
        return inside, which


def load_region(cert, model=None, given=None) -> Region:
    """The region of a certificate (path or dict), of the system its statement states (no
    file the certificate names is imported); the model and cells files are read from beside
    it (`check.reader.read_certificate`: `model` and `given` as there), their sha256 checked
    (re-proving the cells is `safedoa check`'s business). The network is loaded in any case
    (a figure draws it); it bounds the region only when the certificate is verified. A
    certificate without a network (`model_file` null, as with disturbances) has no mlp. With
    disturbances the region is robust: the system keeps them, so `Region.system.f` is f(x, theta)."""
    from ..check.cells import cell_arrays
    from ..check.obligations import relations
    from ..check.reader import CertificateError, read_certificate
    from ..enclosures.network import load_model
    from .grow import Cells

    c = read_certificate(cert, given, model)
    claim, statement = c.claim, c.statement
    failed = [f"{key}: {why}" for key, why, _ in relations(claim, statement) if why]
    if failed:  # a claim that its own numbers do not support is no region
        raise CertificateError(f"the certificate's claim fails the obligation {failed[0]}")
    system = statement.system()
    mlp = None if c.model is None else load_model(c.model, system.n)
    cells = None
    if claim.growth is not None:
        if c.leaves is None:
            raise CertificateError("the certificate's grown cells are in its .leaves.npz: pass the path of the "
                                   "certificate that write_certificate wrote, not the dict certify returned")
        cols, why = cell_arrays(claim.growth, c.arrays())
        if why:
            raise CertificateError(f"the certificate's cells fail the obligation cells: {why}")
        index, rounds, steps, splits = cols
        cells = Cells(system.lo.copy(), system.hi.copy(), claim.growth.shape, index, rounds, steps, splits)
    ly = claim.lyapunov
    return Region(system, claim.P, claim.c2_quadratic, mlp, claim.w2 if claim.verified else -math.inf, cells,
                  c.data, statement.lyapunov if ly else None, ly.level if ly else -math.inf)
