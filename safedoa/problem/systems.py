"""Discrete-time systems x+ = f(x) with a safe set and a verification box.

A `System` is defined once, symbolically (sympy), and everything later stages need is
derived from that definition: the batched torch map, the Jacobian A = Df(0), the Hessians
of f, the safe-set function g(x) = max_j g_j(x) with S = {x : g(x) < 1} (paper, Remark on
the transformation), and the box X = [lo, hi] on which training and verification happen.

The definition is checked against the paper's standing assumptions (Section III): f(0) = 0,
A Schur (local exponential stability), 0 strictly inside S and inside X.
"""
from __future__ import annotations

import copy
import dataclasses
import importlib.util
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Sequence

import numpy as np
import sympy as sp
import torch

from .catalog import CATALOG
from .symbolic import FLOAT, TORCH, UnsupportedExpression, check_supported, closed_loop, evaluate, number

ZERO_TOL = 1e-12  # |f(0)| above this is "origin not an equilibrium"


class InvalidSystem(ValueError):
    """A system definition that violates the paper's assumptions or is malformed."""


@dataclass(frozen=True, eq=False)
class System:
    """x+ = f(x) on R^n, safe set S = {g_j(x) < 1 for all j}, verification box X.

    Args:
        name: identifier used in files and on the command line.
        states: the n sympy symbols x_1..x_n.
        f: n sympy expressions in `states`, the map x+ = f(x).
        domain: n pairs (lo_i, hi_i), the box X with lo_i < 0 < hi_i.
        g: sympy expressions g_j; S = {x : max_j g_j(x) < 1}. Empty: S = R^n.
        dt: the discretisation step, used as the default scale of alpha(x) = dt |x|^2.
        description: one line for listings.
        lyapunov: optionally, a sympy expression L in `states`, a Lyapunov candidate whose
            certified sublevel set serves as a core of the growth (`safedoa.certificates.lyapunov`).
        disturbances: optionally, {theta: (lo, hi), ...}: symbols of f that are not states,
            each free to take any value in its interval at every step (x+ = f(x, theta),
            theta in the box Theta); f(0, theta) = 0 on Theta. A system with disturbances is
            evaluated at a given theta (`at`, `f_theta_torch`); the stages that need one
            map x+ = f(x) ask for `at(theta)` or `nominal()` (`safedoa.truth.robust`: the outer
            estimate of the robust safe DOA).
        inputs: optionally, {u: (lo, hi), ...}: symbols of f that a controller chooses, u in
            the box U with lo < 0 < hi, f(0, 0) = 0 and (A, B) = (D_x f, D_u f)(0, 0)
            stabilisable (x+ = f(x, u); the book's chapter 11, the controlled case). Every stage
            that needs a map x+ = f(x) asks for `closed_loop(K)` (a linear feedback, its bound
            u in U added to the safe set) or `at_input(u)` (one value, for one step).
        subsystems: optionally, the blocks of a network, [[x1, y1], [x2, y2], ...]: a
            partition of the states, each f_i read as a map of its block and the blocks it
            names (the compositional certificate, `safedoa.certificates.compose`).
    """

    name: str
    states: Sequence[sp.Symbol]
    f: Sequence[sp.Expr]
    domain: Sequence[tuple[float, float]]
    g: Sequence[sp.Expr] = ()
    dt: float | None = None
    description: str = ""
    lyapunov: sp.Expr | None = None
    disturbances: object = ()
    inputs: object = ()
    subsystems: object = ()

    def __post_init__(self):
        object.__setattr__(self, "states", tuple(self.states))
        for label in ("f", "g"):
            try:
                object.__setattr__(self, label, tuple(sp.sympify(e) for e in getattr(self, label)))
            except (TypeError, ValueError, sp.SympifyError) as exc:
                self._fail(f"{label} must be a sequence of sympy expressions ({exc})")
        # every number is a Python float from here on, however it was written (int, numpy,
        # sympy Integer, Rational, Float, pi / 3, ...): nothing downstream meets a sympy number
        try:
            pairs = [tuple(b) for b in self.domain]
        except TypeError:
            self._fail(f"domain must be pairs (lo, hi), one per state, got {self.domain!r}")
        if any(len(b) != 2 for b in pairs):
            self._fail(f"domain must be pairs (lo, hi), one per state, got {self.domain!r}")
        object.__setattr__(self, "domain", tuple(
            (self._real(lo, f"domain[{i}] lo"), self._real(hi, f"domain[{i}] hi")) for i, (lo, hi) in enumerate(pairs)))
        if self.dt is not None:
            dt = self._real(self.dt, "dt")
            if dt <= 0:
                self._fail(f"dt must be positive, got {dt}")
            object.__setattr__(self, "dt", dt)
        if self.lyapunov is not None:
            try:
                object.__setattr__(self, "lyapunov", sp.sympify(self.lyapunov))
            except (TypeError, ValueError, sp.SympifyError) as exc:
                self._fail(f"lyapunov must be a sympy expression ({exc})")
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "description", str(self.description))
        object.__setattr__(self, "disturbances", self._intervals(self.disturbances, "disturbance"))
        object.__setattr__(self, "inputs", self._intervals(self.inputs, "input"))
        try:
            object.__setattr__(self, "subsystems", tuple(tuple(sp.sympify(s) for s in b) for b in self.subsystems))
        except (TypeError, sp.SympifyError):
            self._fail(f"subsystems must be lists of states, got {self.subsystems!r}")
        self._validate()

    def _intervals(self, spec, what: str) -> tuple:
        """{theta: (lo, hi)} (or pairs (theta, (lo, hi)), or triples (theta, lo, hi), as
        `disturbances` and `inputs` hold them) as a tuple of (symbol, lo, hi)."""
        try:
            items = list(spec.items()) if hasattr(spec, "items") else [tuple(p) for p in spec]
            out = []
            for item in items:
                sym, *bounds = item
                lo, hi = tuple(bounds[0]) if len(bounds) == 1 else bounds
                out.append((sp.Symbol(sym) if isinstance(sym, str) else sym, lo, hi))
        except (TypeError, ValueError):
            self._fail(f"{what}s must be {{symbol: (lo, hi), ...}}, got {spec!r}")
        for sym, lo, hi in out:
            if not isinstance(sym, sp.Symbol):
                self._fail(f"{'an' if what[0] in 'aeiou' else 'a'} {what} must be a sympy symbol, got {sym!r}")
        return tuple((sym, self._real(lo, f"{what} {sym} lo"), self._real(hi, f"{what} {sym} hi"))
                     for sym, lo, hi in out)

    def _real(self, value, field: str) -> float:
        """`value` as a finite Python float, or an error naming `field`."""
        try:
            v = float(value) if isinstance(value, (int, float, np.number)) and not isinstance(value, bool) \
                else float(sp.sympify(value))
        except (TypeError, ValueError, sp.SympifyError):
            self._fail(f"{field} must be a real number, got {value!r}")
        if not np.isfinite(v):
            self._fail(f"{field} must be finite, got {value!r}")
        return v

    # ---- validation -------------------------------------------------------------------
    def _fail(self, msg):
        raise InvalidSystem(f"system {self.name!r}: {msg}")

    def _validate(self):
        n = len(self.states)
        if n == 0:
            self._fail("no states given")
        if not all(isinstance(s, sp.Symbol) for s in self.states):
            self._fail("states must be sympy symbols")
        if len(set(self.states)) != n:
            self._fail("states must be distinct symbols")
        if len(self.f) != n:
            self._fail(f"f has {len(self.f)} components but there are {n} states")
        if len(self.domain) != n:
            self._fail(f"domain must be {n} pairs (lo, hi), one per state, got {len(self.domain)}")
        known = set(self.states)
        if self.disturbances and self.inputs:
            self._fail("inputs and disturbances together are not supported: certify the controlled system "
                       "without disturbances, or the disturbed one without inputs")
        if self.disturbances or self.inputs:
            self._validate_parameters()
        for label, exprs in (("f", self.f), ("g", self.g), ("lyapunov", () if self.lyapunov is None else (self.lyapunov,))):
            for j, e in enumerate(exprs):
                extra = e.free_symbols - known - (set(self.theta) | set(self.u) if label == "f" else set())
                if extra:
                    self._fail(f"{label}[{j}] uses symbols {sorted(map(str, extra))} that are not states")
                try:
                    check_supported(e, f"{label}[{j}]")
                except UnsupportedExpression as exc:
                    self._fail(str(exc))
        lo, hi = self.lo, self.hi
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            self._fail(f"domain bounds must be finite, got {self.domain}")
        if np.any(lo >= hi):
            i = int(np.argmax(lo >= hi))
            self._fail(f"domain is empty along {self.states[i]}: lo = {lo[i]} >= hi = {hi[i]}")
        if np.any(lo >= 0) or np.any(hi <= 0):
            i = int(np.argmax((lo >= 0) | (hi <= 0)))
            self._fail(
                f"the origin is not inside the box X: {self.states[i]} ranges over [{lo[i]}, {hi[i]}]"
            )
        if self.disturbances:  # every check below, on the system at sampled theta
            for theta in self.theta_samples():
                try:
                    self.at(theta)
                except InvalidSystem as exc:
                    where = ", ".join(f"{s} = {v:.6g}" for s, v in zip(self.theta, theta))
                    self._fail(f"at {where}: {str(exc).split(': ', 1)[1]}")
            return
        if self.inputs:  # the checks below at u = 0 and at U's corners, then (A, B) stabilisable
            self._validate_inputs()
            return
        f0 = self.evaluate_point(np.zeros(n))
        if not np.all(np.isfinite(f0)):
            self._fail(f"f(0) is not finite: {f0.tolist()}")
        if np.max(np.abs(f0)) > ZERO_TOL:
            self._fail(f"the origin is not an equilibrium: f(0) = {f0.tolist()}")
        if self.g:
            g0 = [evaluate(e, dict(zip(self.states, [0.0] * n)), FLOAT) for e in self.g]
            if not np.all(np.isfinite(g0)):
                self._fail(f"g(0) is not finite: {g0}")
            if max(g0) >= 1:
                self._fail(f"the origin is not strictly safe: g(0) = {max(g0)} >= 1")
        self._check_finite_on_X()
        A = self.A
        if not np.all(np.isfinite(A)):
            self._fail(f"Df(0) is not finite: {A.tolist()}")
        if self.spectral_radius >= 1:
            self._fail(
                f"the linearisation A = Df(0) is not Schur: spectral radius {self.spectral_radius:.6g} >= 1"
            )

    def _validate_parameters(self):
        what, declared = ("input", self.inputs) if self.inputs else ("disturbance", self.disturbances)
        names = [s for s, _, _ in declared]
        if len(set(names)) != len(names):
            self._fail(f"{'an' if what == 'input' else 'a'} {what} is declared twice: {[str(s) for s in names]}")
        for sym, lo, hi in declared:
            if sym in set(self.states):
                self._fail(f"the {what} {sym} is also a state")
            if lo > hi:
                self._fail(f"the {what} {sym} has an empty interval [{lo}, {hi}] (lo > hi)")
            if what == "input" and not lo < 0 < hi:
                self._fail(f"0 is not inside U: the input {sym} ranges over [{lo:g}, {hi:g}] (the core's "
                           "linear feedback u = K x takes both signs near the origin)")
        for label, exprs in (("g", self.g), ("lyapunov", () if self.lyapunov is None else (self.lyapunov,))):
            for j, e in enumerate(exprs):
                used = e.free_symbols & set(names)
                if used:
                    self._fail(f"{label}[{j}] uses the {what} {sorted(map(str, used))}: the safe set and "
                               "a Lyapunov candidate are functions of the states alone")

    def _validate_inputs(self):
        """f(0, 0) = 0, the origin strictly safe, f finite on X at u = 0 and at U's corners,
        and (A, B) stabilisable (the Hautus test: rank [A - lambda I, B] = n at every
        eigenvalue |lambda| >= 1 of A)."""
        lo, hi = self.U
        corners = [lo + (hi - lo) * np.array([(c >> d) & 1 for d in range(len(lo))], float)
                   for c in range(2 ** min(len(lo), 8))]
        for u in [np.zeros(len(lo)), *corners]:
            where = ", ".join(f"{s} = {v:.6g}" for s, v in zip(self.u, u))
            at = self.at_input(u)
            if any(e.has(sp.I, sp.zoo, sp.nan, sp.oo, -sp.oo) for e in at.f):
                self._fail(f"at {where}: f is not finite and real on X (sympy finds an imaginary or infinite constant)")
            try:
                at._check_finite_on_X()
            except InvalidSystem as exc:
                self._fail(f"at {where}: {str(exc).split(': ', 1)[1]}")
        zero = self.at_input(np.zeros(len(lo)))
        f0 = zero.evaluate_point(np.zeros(self.n))
        if not np.all(np.isfinite(f0)) or np.max(np.abs(f0)) > ZERO_TOL:
            self._fail(f"the origin is not an equilibrium at u = 0: f(0, 0) = {f0.tolist()}")
        if self.g and zero.g_point(np.zeros(self.n)) >= 1:
            self._fail(f"the origin is not strictly safe: g(0) = {zero.g_point(np.zeros(self.n))} >= 1")
        A, B = self.A, self.B
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
            self._fail(f"D_x f(0, 0) or D_u f(0, 0) is not finite: A = {A.tolist()}, B = {B.tolist()}")
        for lam in np.linalg.eigvals(A):
            if abs(lam) >= 1 - 1e-12 and np.linalg.matrix_rank(np.hstack([A - lam * np.eye(self.n), B]), tol=1e-9) < self.n:
                self._fail(f"(A, B) of the linearisation is not stabilisable: the mode of A at eigenvalue "
                           f"{complex(lam):.6g} (|lambda| >= 1) is not reached by the inputs")

    @property
    def theta(self) -> tuple:
        """The disturbance symbols (empty without disturbances)."""
        return tuple(s for s, _, _ in self.disturbances)

    @property
    def u(self) -> tuple:
        """The input symbols (empty without inputs)."""
        return tuple(s for s, _, _ in self.inputs)

    @property
    def U(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the input box U."""
        return (np.array([lo for _, lo, _ in self.inputs], float), np.array([hi for _, _, hi in self.inputs], float))

    def at_input(self, u) -> "System":
        """The map x+ = f(x, u) at one input value u (in the order of `u`), without inputs:
        what one step of a grown cell bounds. It is not validated as a system to certify (its
        origin is an equilibrium only at u = 0)."""
        values = [float(v) for v in np.asarray(u, float).reshape(-1)]
        if len(values) != len(self.inputs):
            self._fail(f"expected {len(self.inputs)} input values, got {len(values)}")
        sub = {s: number(v) for s, v in zip(self.u, values)}
        out = copy.copy(self)
        for k in ("jacobian", "hessians", "A", "spectral_radius", "B"):
            out.__dict__.pop(k, None)  # cached for the controlled system: not this map's
        object.__setattr__(out, "f", tuple(e.subs(sub) for e in self.f))
        object.__setattr__(out, "inputs", ())
        return out

    def closed_loop(self, K) -> "System":
        """The plain system x+ = f(x, K x) under the linear feedback u = K x (K: m x n), its
        safe set S with the bound K x in U added (g = (K x)_i / hi_i and (K x)_i / lo_i below
        1): a safe ROA of it is one of the controlled system with u = K x admissible on it."""
        K = np.asarray(K, float)
        if K.shape != (len(self.inputs), self.n) or not np.all(np.isfinite(K)):
            self._fail(f"a feedback K must be a finite {len(self.inputs)} x {self.n} matrix, got shape {K.shape}")
        f, g = closed_loop(self.f, self.g, self.states, self.inputs, K)
        return dataclasses.replace(self, name=f"{self.name}_closed_loop", f=f, g=g, inputs=())

    @property
    def axes(self) -> tuple:
        """The symbols of a box's columns, those of `X_Theta`: the states, then the disturbances."""
        return (*self.states, *self.theta)

    @property
    def Theta(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the disturbance box."""
        return (np.array([lo for _, lo, _ in self.disturbances], float),
                np.array([hi for _, _, hi in self.disturbances], float))

    @property
    def X_Theta(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the box the conditions are proved on: X, or X x Theta (the states'
        columns first) with disturbances."""
        lo_T, hi_T = self.Theta
        return np.concatenate([self.lo, lo_T]), np.concatenate([self.hi, hi_T])

    def theta_samples(self, random: int = 16) -> np.ndarray:
        """Theta's vertices (up to 2^10), its centre and `random` points of a fixed sequence:
        where a system with disturbances is checked."""
        lo, hi = self.Theta
        p = len(lo)
        corners = np.array([[(c >> d) & 1 for d in range(min(p, 10))] for c in range(2 ** min(p, 10))], float)
        corners = np.hstack([corners, np.full((len(corners), p - corners.shape[1]), 0.5)])
        k = np.arange(1, random + 1)
        u = np.stack([_radical_inverse(k, [2, 3, 5, 7, 11, 13][d % 6]) for d in range(p)], 1)
        return np.unique(lo + np.vstack([corners, np.full((1, p), 0.5), u]) * (hi - lo), axis=0)

    def at(self, theta) -> "System":
        """The system x+ = f(x, theta) at one value of the disturbances (a sequence in the
        order of `theta`, or {symbol or name: value}), without disturbances."""
        if hasattr(theta, "items"):
            given = {str(k): v for k, v in theta.items()}
            unknown = set(given) - {str(s) for s in self.theta}
            if unknown:
                self._fail(f"unknown disturbance {sorted(unknown)}: the system has {[str(s) for s in self.theta]}")
            theta = [given.get(str(s), (lo + hi) / 2) for s, lo, hi in self.disturbances]
        values = [float(v) for v in theta]
        if len(values) != len(self.theta):
            self._fail(f"expected {len(self.theta)} disturbance values, got {len(values)}")
        sub = {t: number(v) for t, v in zip(self.theta, values)}
        return dataclasses.replace(self, f=[e.subs(sub) for e in self.f], disturbances=())

    def nominal(self) -> "System":
        """The system at the centre of Theta (the system itself without disturbances)."""
        lo, hi = self.Theta
        return self.at((lo + hi) / 2) if self.disturbances else self

    def with_disturbances(self, changes: dict) -> "System":
        """The system with some disturbance intervals replaced ({name: (lo, hi)}): an unknown
        name is refused."""
        known = {str(s): (s, lo, hi) for s, lo, hi in self.disturbances}
        unknown = set(changes) - set(known)
        if unknown:
            self._fail(f"unknown disturbance {sorted(unknown)}: the system has {sorted(known) or 'none'}")
        return dataclasses.replace(self, disturbances={s: changes.get(name, (lo, hi))
                                                       for name, (s, lo, hi) in known.items()})

    def f_theta_torch(self, x: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """Batched f(x, theta): x (batch, n) and theta (batch, p) -> (batch, n)."""
        self.check_batch(x)
        env = {s: x[:, i] for i, s in enumerate(self.states)} | {s: theta[:, i] for i, s in enumerate(self.theta)}
        return torch.stack([evaluate(e, env, TORCH, like=x[:, 0]) for e in self.f], dim=1)

    def f_input_torch(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Batched f(x, u): x (batch, n) and u (batch, m) -> (batch, n)."""
        self.check_batch(x)
        env = {s: x[:, i] for i, s in enumerate(self.states)} | {s: u[:, i] for i, s in enumerate(self.u)}
        return torch.stack([evaluate(e, env, TORCH, like=x[:, 0]) for e in self.f], dim=1)

    def _nominal_only(self, what: str):
        if self.inputs:
            where = ", ".join(f"{s} in [{lo:g}, {hi:g}]" for s, lo, hi in self.inputs)
            self._fail(f"it has inputs ({where}): {what} needs a feedback, System.closed_loop(K) or "
                       "System.at_input(u)")
        if self.disturbances:
            where = ", ".join(f"{s} in [{lo:g}, {hi:g}]" for s, lo, hi in self.disturbances)
            self._fail(f"it has disturbances ({where}): {what} needs a value of them, "
                       "System.at(theta) or System.nominal()")

    def _check_finite_on_X(self, samples: int = 4096):
        """f and g must be finite on X: evaluated at its corners (2^n, up to 10 axes), its
        centre and `samples` points of a fixed Halton-like sequence (a NaN there, from sqrt or
        log of a negative number, 0 / 0, ..., would poison training and verification)."""
        n, lo, hi = self.n, self.lo, self.hi
        primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53]
        k = np.arange(1, samples + 1)
        u = np.stack([_radical_inverse(k, primes[d % len(primes)]) for d in range(n)], 1)
        corners = np.array([[(c >> d) & 1 for d in range(min(n, 10))] for c in range(2 ** min(n, 10))], float)
        if n > 10:
            corners = np.hstack([corners, np.zeros((len(corners), n - 10))])
        pts = lo + np.vstack([corners, np.full((1, n), 0.5), u]) * (hi - lo)
        x = torch.from_numpy(pts)
        with torch.no_grad():
            bad_f = ~torch.isfinite(self.f_torch(x)).all(1)
            bad_g = torch.isnan(self.g_torch(x))
        for which, bad in (("f", bad_f), ("g", bad_g)):
            if bad.any():
                p = pts[int(bad.nonzero()[0, 0])]
                self._fail(f"{which} is not {'finite' if which == 'f' else 'defined'} at x = "
                           f"{np.round(p, 6).tolist()} in X")

    # ---- derived data -------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.states)

    @property
    def lo(self) -> np.ndarray:
        return np.array([b[0] for b in self.domain], dtype=float)

    @property
    def hi(self) -> np.ndarray:
        return np.array([b[1] for b in self.domain], dtype=float)

    @property
    def volume(self) -> float:
        """Volume (area in 2-D) of the box X."""
        return float(np.prod(self.hi - self.lo))

    @cached_property
    def jacobian(self) -> sp.Matrix:
        if not self.inputs:
            self._nominal_only("Df")
        return sp.Matrix(self.f).jacobian(self.states)

    @cached_property
    def hessians(self) -> list[sp.Matrix]:
        """Hessian of each component f_i, as sympy matrices."""
        self._nominal_only("the Hessians of f")
        return [sp.hessian(e, self.states) for e in self.f]

    @cached_property
    def A(self) -> np.ndarray:
        """A = Df(0) (with inputs: D_x f(0, 0))."""
        zero = dict(zip(self.states + self.u, [0.0] * (self.n + len(self.u))))
        return np.array(
            [[evaluate(e, zero, FLOAT) for e in row] for row in self.jacobian.tolist()], dtype=float
        )

    @cached_property
    def B(self) -> np.ndarray:
        """B = D_u f(0, 0), n x m (m inputs; n x 0 without)."""
        zero = dict(zip(self.states + self.u, [0.0] * (self.n + len(self.u))))
        rows = sp.Matrix(self.f).jacobian(self.u).tolist() if self.u else [[] for _ in self.f]
        return np.array([[evaluate(e, zero, FLOAT) for e in row] for row in rows], dtype=float).reshape(self.n, len(self.u))

    @cached_property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.A))))

    # ---- evaluation -------------------------------------------------------------------
    def evaluate_point(self, x, theta=None) -> np.ndarray:
        """f(x) (with disturbances: f(x, theta)) at one point in plain float64 arithmetic (the
        reference evaluation)."""
        if theta is None:
            self._nominal_only("f(x)")
        env = dict(zip(self.states, map(float, x))) | dict(zip(self.theta, map(float, () if theta is None else theta)))
        return np.array([_safe_float(evaluate(e, env, FLOAT)) for e in self.f])

    def g_point(self, x) -> float:
        """g(x) = max_j g_j(x) at one point in float64; -inf when there is no obstacle."""
        env = dict(zip(self.states, map(float, x)))
        return max((_safe_float(evaluate(e, env, FLOAT)) for e in self.g), default=-np.inf)

    def f_torch(self, x: torch.Tensor) -> torch.Tensor:
        """Batched f: x of shape (batch, n) -> (batch, n), same dtype and device as x."""
        self._nominal_only("f(x)")
        self.check_batch(x)
        env = {s: x[:, i] for i, s in enumerate(self.states)}
        return torch.stack([evaluate(e, env, TORCH, like=x[:, 0]) for e in self.f], dim=1)

    def g_torch(self, x: torch.Tensor) -> torch.Tensor:
        """Batched g = max_j g_j: (batch, n) -> (batch,); -inf everywhere without obstacles."""
        self.check_batch(x)
        if not self.g:
            return torch.full_like(x[:, 0], -torch.inf)
        env = {s: x[:, i] for i, s in enumerate(self.states)}
        gs = [evaluate(e, env, TORCH, like=x[:, 0]) for e in self.g]
        return torch.stack(gs, dim=1).amax(dim=1)

    def in_box(self, x: torch.Tensor) -> torch.Tensor:
        lo = torch.as_tensor(self.lo, dtype=x.dtype, device=x.device)
        hi = torch.as_tensor(self.hi, dtype=x.dtype, device=x.device)
        return ((x >= lo) & (x <= hi)).all(dim=1)

    def check_batch(self, x):
        """Refuse `x` unless it is a tensor of shape (batch, n)."""
        if not isinstance(x, torch.Tensor) or x.ndim != 2 or x.shape[1] != self.n:
            shape = tuple(x.shape) if hasattr(x, "shape") else type(x).__name__
            raise InvalidSystem(
                f"system {self.name!r}: expected a tensor of shape (batch, {self.n}), got {shape}"
            )

    def __repr__(self):
        theta = f", disturbances={[(str(s), lo, hi) for s, lo, hi in self.disturbances]}" if self.disturbances else ""
        u = f", inputs={[(str(s), lo, hi) for s, lo, hi in self.inputs]}" if self.inputs else ""
        return f"System({self.name!r}, n={self.n}, obstacles={len(self.g)}, box={list(self.domain)}{theta}{u})"


def _radical_inverse(k: np.ndarray, base: int) -> np.ndarray:
    """The van der Corput sequence in `base` at the integers k (points of [0, 1))."""
    out, f = np.zeros(len(k)), 1.0 / base
    k = k.copy()
    while k.any():
        out += f * (k % base)
        k //= base
        f /= base
    return out


def _safe_float(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


# ---- the paper's systems (Section XI) ------------------------------------------------------

def van_der_pol(dt: float = CATALOG["van_der_pol"].dt) -> System:
    """Reversed Van der Pol oscillator, Euler step dt, obstacle of radius 1/4 at (1, 1)."""
    x1, x2 = sp.symbols("x1 x2")
    dt_ = sp.Float(dt)
    return System(
        name="van_der_pol",
        states=[x1, x2],
        f=[x1 - dt_ * x2, x2 + dt_ * (x1 + (x1**2 - 1) * x2)],
        domain=list(CATALOG["van_der_pol"].domain),
        g=[1 + sp.Rational(1, 4) - ((x1 - 1) ** 2 + (x2 - 1) ** 2) / sp.Rational(1, 4)],
        dt=dt,
        description=CATALOG["van_der_pol"].description,
    )


def two_machine(dt: float = CATALOG["two_machine"].dt) -> System:
    """Two-machine power system, Euler step dt, two obstacles of radius 1/8."""
    x1, x2 = sp.symbols("x1 x2")
    dt_ = sp.Float(dt)
    r2 = sp.Rational(1, 64)
    return System(
        name="two_machine",
        states=[x1, x2],
        f=[
            x1 + dt_ * x2,
            x2 - dt_ * (x2 / 2 + sp.sin(x1 + sp.pi / 3) - sp.sin(sp.pi / 3)),
        ],
        domain=list(CATALOG["two_machine"].domain),
        g=[
            1 + r2 - ((x1 - sp.Rational(1, 4)) ** 2 + (x2 - sp.Rational(1, 4)) ** 2),
            1 + r2 - ((x1 - sp.Rational(1, 4)) ** 2 + (x2 + sp.Rational(1, 4)) ** 2),
        ],
        dt=dt,
        description=CATALOG["two_machine"].description,
    )


def van_der_pol_mu(delta: float = 0.2, dt: float = CATALOG["van_der_pol"].dt) -> System:
    """`van_der_pol` with its damping coefficient mu a disturbance in [1 - delta, 1 + delta]:
    x2+ = x2 + dt (x1 + mu (x1^2 - 1) x2). At mu = 1 it is `van_der_pol` itself."""
    base, mu = van_der_pol(dt), sp.Symbol("mu")
    x1, x2 = base.states
    f = [base.f[0], x2 + sp.Float(dt) * (x1 + mu * (x1**2 - 1) * x2)]
    return dataclasses.replace(base, name="van_der_pol_mu", f=f, disturbances={mu: (1 - delta, 1 + delta)},
                               description=f"{base.description}; damping mu in [{1 - delta:g}, {1 + delta:g}]")


def two_machine_damping(lo: float = 0.4, hi: float = 0.6, dt: float = CATALOG["two_machine"].dt) -> System:
    """`two_machine` with its damping 1/2 a disturbance d in [lo, hi]:
    x2+ = x2 - dt (d x2 + sin(x1 + pi/3) - sin(pi/3)). At d = 1/2 it is `two_machine` itself."""
    base, d = two_machine(dt), sp.Symbol("d")
    x1, x2 = base.states
    f = [base.f[0], x2 - sp.Float(dt) * (d * x2 + sp.sin(x1 + sp.pi / 3) - sp.sin(sp.pi / 3))]
    return dataclasses.replace(base, name="two_machine_damping", f=f, disturbances={d: (lo, hi)},
                               description=f"{base.description}; damping in [{lo:g}, {hi:g}]")


def power_4d(dt: float = CATALOG["power_4d"].dt) -> System:
    """4-D two-generator bus power system (Section XI-C), no obstacle."""
    x1, x2, x3, x4 = sp.symbols("x1 x2 x3 x4")
    a1 = a2 = sp.Integer(1)
    b1 = b2 = sp.Rational(1, 2)
    d1, d2 = sp.Rational(2, 5), sp.Rational(1, 2)
    dt_ = sp.Float(dt)
    R2 = -a1 * sp.sin(x1) - b1 * sp.sin(x1 - x3) - d1 * x2
    R4 = -a2 * sp.sin(x3) - b2 * sp.sin(x3 - x1) - d2 * x4
    # the swing equations' energy (Chiang, Chapter 5), plus a small damping cross term
    energy = (x2**2 + x4**2) / 2 + a1 * (1 - sp.cos(x1)) + a2 * (1 - sp.cos(x3)) + b1 * (1 - sp.cos(x1 - x3))
    L = energy + sp.Rational(1, 10) * (x1 * x2 + x3 * x4) + sp.Rational(1, 20) * (d1 * x1**2 + d2 * x3**2)
    return System(
        name="power_4d",
        states=[x1, x2, x3, x4],
        f=[x1 + dt_ * x2, x2 + dt_ * R2, x3 + dt_ * x4, x4 + dt_ * R4],
        domain=list(CATALOG["power_4d"].domain),
        dt=dt,
        description=CATALOG["power_4d"].description,
        lyapunov=L,
    )


def pendulum_torque(dt: float = CATALOG["pendulum_torque"].dt, torque: float = 0.8) -> System:
    """An inverted pendulum, angle x1 from upright and rate x2, damped, driven by a torque u:
    x1+ = x1 + dt x2, x2+ = x2 + dt (sin x1 - x2 / 2 + u), u in [-torque, torque]. Without
    control the upright position is unstable (Df(0) has an eigenvalue above 1); the bound
    binds: beyond sin x1 = torque no torque holds it, so its safe null-controllability region
    is a band along the stable directions (the book's chapter 11)."""
    x1, x2, u = sp.symbols("x1 x2 u")
    h = sp.Float(dt)
    return System("pendulum_torque", [x1, x2], [x1 + h * x2, x2 + h * (sp.sin(x1) - x2 / 2 + u)],
                  list(CATALOG["pendulum_torque"].domain), dt=dt, inputs={u: (-torque, torque)},
                  description=CATALOG["pendulum_torque"].description)


def double_integrator(dt: float = CATALOG["double_integrator"].dt) -> System:
    """A double integrator, position x1 and velocity x2, pushed by a force u in [-1, 1]:
    x1+ = x1 + dt x2, x2+ = x2 + dt u, with an obstacle of radius 1/4 at (3/4, -1/4) across
    the way home from the right (the book's chapter 11)."""
    x1, x2, u = sp.symbols("x1 x2 u")
    h, r2 = sp.Float(dt), sp.Rational(1, 16)
    return System("double_integrator", [x1, x2], [x1 + h * x2, x2 + h * u], list(CATALOG["double_integrator"].domain),
                  g=[1 + r2 - ((x1 - sp.Rational(3, 4)) ** 2 + (x2 + sp.Rational(1, 4)) ** 2)], dt=dt,
                  inputs={u: (-1, 1)}, description=CATALOG["double_integrator"].description)


def pendulum_actuator(dt: float = CATALOG["pendulum_actuator"].dt, torque: float = 0.8, lag: float = 0.5) -> System:
    """`pendulum_torque` driven through a first-order actuator: the torque is a third state
    x3 that follows the command u with the time constant `lag`, x3+ = x3 + dt (u - x3) / lag,
    u in [-torque, torque]. Unstable without control, the bound binds, and the torque
    lags, so that a cell must hold its command for several steps before the state moves on
    (the book's chapter 11: its 3-D example)."""
    x1, x2, x3, u = sp.symbols("x1 x2 x3 u")
    h = sp.Float(dt)
    return System("pendulum_actuator", [x1, x2, x3],
                  [x1 + h * x2, x2 + h * (sp.sin(x1) - x2 / 2 + x3), x3 + h * (u - x3) / sp.Float(lag)],
                  list(CATALOG["pendulum_actuator"].domain), dt=dt, inputs={u: (-torque, torque)},
                  description=CATALOG["pendulum_actuator"].description)


REGISTRY = {"van_der_pol": van_der_pol, "two_machine": two_machine, "power_4d": power_4d,
            "pendulum_torque": pendulum_torque, "double_integrator": double_integrator,
            "pendulum_actuator": pendulum_actuator}  # the makers of `CATALOG`


def oscillator_ring(p: int = 3, k=sp.Rational(1, 20), c=sp.Rational(3, 5), cubic=1, obstacle: bool = True,
                    box: float = 1.5) -> System:
    """p softening Duffing oscillators on a ring, Euler step dt = 1/10, each coupled to its two
    neighbours by springs k: x_i+ = x_i + dt y_i, y_i+ = y_i + dt (-x_i + cubic x_i^3 - c y_i
    + k (x_(i-1) + x_(i+1) - 2 x_i)); with `obstacle`, a disc of radius 1/25 about (1/2, 1/2)
    in the first oscillator's plane; X = [-box, box]^(2p); the blocks (x_i, y_i) declared as
    its subsystems (the networks of chapter 18)."""
    dt = sp.Rational(1, 10)
    xs, ys = sp.symbols(f"x1:{p + 1}"), sp.symbols(f"y1:{p + 1}")
    f = []
    for i in range(p):
        spring = k * (xs[i - 1] + xs[(i + 1) % p] - 2 * xs[i]) if p > 1 else 0
        f += [xs[i] + dt * ys[i], ys[i] + dt * (-xs[i] + cubic * xs[i]**3 - c * ys[i] + spring)]
    half = sp.Rational(1, 2)
    g = [1 + sp.Rational(1, 25) - ((xs[0] - half)**2 + (ys[0] - half)**2) / sp.Rational(1, 25)]
    return System(name=f"ring_{2 * p}d", states=[s for xy in zip(xs, ys) for s in xy], f=f,
                  domain=[(-box, box)] * (2 * p), g=g if obstacle else (), dt=0.1,
                  subsystems=[[xs[i], ys[i]] for i in range(p)])


def _from_file(spec: str):
    """The object NAME that the Python file of `path/to/file.py:NAME` defines."""
    path, name = spec.rsplit(":", 1)
    file = Path(path)
    if not file.is_file():
        raise InvalidSystem(f"system file {path!r} does not exist")
    module_spec = importlib.util.spec_from_file_location(f"safedoa_user_{file.stem}", file)
    module = importlib.util.module_from_spec(module_spec)
    try:
        module_spec.loader.exec_module(module)
    except InvalidSystem:
        raise
    except Exception as exc:  # a user file that does not run: say which and why
        raise InvalidSystem(f"system file {path!r} failed to load: {type(exc).__name__}: {exc}") from exc
    if not hasattr(module, name):
        raise InvalidSystem(f"system file {path!r} defines no {name!r}")
    return getattr(module, name)


def load_system(spec: str | System) -> System:
    """A registered name (`van_der_pol`) or a user file `path/to/file.py:NAME`."""
    if isinstance(spec, System):
        return spec
    if spec in REGISTRY:
        return REGISTRY[spec]()
    if ":" not in spec:
        raise InvalidSystem(
            f"unknown system {spec!r}: use one of {', '.join(REGISTRY)} or path/to/file.py:NAME"
        )
    obj = _from_file(spec)
    if callable(obj) and not isinstance(obj, System):
        obj = obj()
    if not isinstance(obj, System):
        raise InvalidSystem(f"{spec!r} is a {type(obj).__name__}, not a safedoa.System")
    return obj


def with_lyapunov(system: System, spec: str) -> System:
    """The system with the Lyapunov candidate L that `path/to/file.py:NAME` defines (a sympy
    expression in the system's states, or a function of the system that returns one)."""
    if ":" not in spec:
        raise InvalidSystem(f"a Lyapunov candidate is given as path/to/file.py:NAME, got {spec!r}")
    L = _from_file(spec)
    if callable(L) and not isinstance(L, sp.Basic):
        L = L(system)
    return dataclasses.replace(system, lyapunov=L)
