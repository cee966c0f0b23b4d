"""The registered systems as facts: name, dimension, obstacles, time step, the box X and a
description, readable without building a system (`safedoa systems` lists them without
importing sympy or torch).

`safedoa.problem.systems` builds each registered system from its entry here (its X, time step and
description), and a test checks every entry against the system it builds.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Entry:
    """One registered system, as `safedoa systems` lists it."""

    name: str
    n: int
    obstacles: int
    dt: float
    domain: tuple
    description: str

    def line(self) -> str:
        box = " x ".join(f"[{lo:g}, {hi:g}]" for lo, hi in self.domain)
        return f"{self.name:12s} n={self.n}  obstacles={self.obstacles}  dt={self.dt}  X={box}\n  {self.description}"


CATALOG = {e.name: e for e in (
    Entry("van_der_pol", 2, 1, 0.1, ((-2.5, 2.5), (-3.5, 3.5)),
          "reversed Van der Pol oscillator (Section XI-A), obstacle at (1, 1), radius 1/4"),
    Entry("two_machine", 2, 2, 0.1, ((-1.0, 1.0), (-0.5, 0.5)),
          "two-machine power system (Section XI-B), obstacles at (0.25, +-0.25), radius 1/8"),
    Entry("power_4d", 4, 0, 0.05, ((-3.5, 3.5),) * 4,
          "4-D two-generator bus power system (Section XI-C), no obstacle"),
    Entry("pendulum_torque", 2, 0, 0.1, ((-1.5, 1.5), (-2.5, 2.5)),
          "inverted pendulum, torque u in [-0.8, 0.8]: unstable without control (chapter 11)"),
    Entry("double_integrator", 2, 1, 0.1, ((-2.0, 2.0), (-2.0, 2.0)),
          "double integrator, force u in [-1, 1], obstacle at (3/4, -1/4), radius 1/4"),
    Entry("pendulum_actuator", 3, 0, 0.1, ((-1.5, 1.5), (-2.5, 2.5), (-1.0, 1.0)),
          "inverted pendulum driven through a lagging actuator (torque x3), command u in [-0.8, 0.8]"),
)}
