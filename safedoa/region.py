"""The certified region of a certificate file, as a set: which points it contains.

A certificate (CERT.json) certifies the union of
- the quadratic ROA {V_P(x) <= c2_quadratic} (Section IX-A);
- the neural ROA {x in X : W_N(x) <= w2}, when its conditions are verified (shell or paper form);
- the Lyapunov core {x in X : L(x) <= level}, when it has one (`safedoa.lyapunov`);
- the grown cells, when it has them (`safedoa.grow`).

`Region.contains` evaluates V_P and W_N in plain float64 at the points, so that scripts can run
their own Monte Carlo checks on any certificate (`safedoa member CERT.json POINTS.npy`).
"""
from __future__ import annotations

import hashlib
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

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
            from .bounds import SymbolicFunction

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


def load_region(cert) -> Region:
    """The region of a certificate (path or dict); the model and cells files are read from
    beside it, the cells only when their sha256 is the certificate's (re-proving them is
    `safedoa check`'s business). The network is loaded in any case (a figure draws it); it
    bounds the region only when the certificate is verified."""
    from .grow import Cells
    from .network import load_model
    from .systems import certified_system

    path = None
    if not isinstance(cert, dict):
        path = Path(cert)
        if not path.is_file():
            raise FileNotFoundError(f"certificate {path} does not exist")
        try:
            cert = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"certificate {path} is not valid JSON ({exc})") from None
    if not isinstance(cert, dict):
        raise ValueError(f"certificate {path} is not a JSON object: not a safedoa certificate")
    missing = [k for k in ("system", "box", "model_file", "P", "c2_quadratic", "w2") if k not in cert]
    if missing:
        raise ValueError(f"certificate {path or ''} lacks {', '.join(missing)}: not a safedoa certificate")
    system = certified_system(cert)
    mlp = load_model(cert["model_file"], system.n)
    cells = None
    if "growth" in cert:
        if "leaves_file" not in cert:
            raise ValueError("the certificate's grown cells are in its .leaves.npz: pass the path of the "
                             "certificate that write_certificate wrote, not the dict certify returned")
        folder = path.parent if path is not None else Path(".")
        leaves = folder / cert["leaves_file"]
        if not leaves.is_file():
            raise FileNotFoundError(f"the certificate's cells file {leaves} does not exist")
        if "leaves_sha256" in cert and hashlib.sha256(leaves.read_bytes()).hexdigest() != cert["leaves_sha256"]:
            raise ValueError(f"the cells file {leaves} does not match the certificate's hash")
        try:
            with np.load(leaves, allow_pickle=False) as data:
                arrays = [np.array(data[k]) for k in ("cells_index", "cells_round", "cells_steps")]
                arrays.append(np.array(data["cells_splits"]) if "cells_splits" in data else None)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"the cells file {leaves} could not be read ({type(exc).__name__}: {exc})") from None
        g = cert["growth"]
        cells = Cells(system.lo.copy(), system.hi.copy(), tuple(g["shape"]), *arrays)
    ly = cert.get("lyapunov")
    if ly and (system.lyapunov is None or str(system.lyapunov) != ly["expr"]):
        raise ValueError("the system's Lyapunov candidate is not the certificate's")
    return Region(system, np.array(cert["P"]), cert["c2_quadratic"], mlp,
                  cert["w2"] if cert.get("verified") else -math.inf, cells, cert,
                  system.lyapunov if ly else None, ly["level"] if ly else -math.inf)
