"""Every option of the command line, defined once (as pip's `cmdoptions`): an `Option` is its
flags and argparse keywords, and a command adds the ones it takes (`add`). An option whose
meaning differs between commands is a different option with its own name here (`EPS`, the
neural conditions' margin, and `QUAD_EPS`, the quadratic one's).

This module imports argparse and the default counts only, so that `--help` and a refused
option answer before anything is imported.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field

from ..base.defaults import CELLS, DEFAULT_BOXES, DEFAULT_STALL, QUAD_BOXES, SPLIT


@dataclass(frozen=True)
class Option:
    """`parser.add_argument(*flags, **kwargs)`, kept to be added to every command that takes it."""

    flags: tuple
    kwargs: dict = field(default_factory=dict)

    def add(self, parser: argparse.ArgumentParser, **changes) -> None:
        """Add it to `parser`; `changes` override its keywords (a command's own help or default)."""
        parser.add_argument(*self.flags, **(self.kwargs | changes))


def option(*flags, **kwargs) -> Option:
    return Option(flags, kwargs)


def add(parser: argparse.ArgumentParser, *options: Option) -> None:
    """Add each of `options` to `parser`."""
    for o in options:
        o.add(parser)


# ---- argparse types: a bad value is refused by the parser, before any import or work --------

def count(least: int = 1, kind=int):
    """A number (`kind`) of at least `least` (a count, or seconds with kind=float and least 0,
    where 0 itself is refused)."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if not (v > least if kind is float else v >= least) or v != v:
            words = "positive" if least == 1 or kind is float else f"at least {least}"
            raise argparse.ArgumentTypeError(f"must be {words}, got {text}")
        return v
    return parse


def interval(spec: str):
    """NAME=LO:HI (or NAME=V, the point V): (name, lo, hi), refused when malformed or empty."""
    name, eq, rng = spec.partition("=")
    parts = rng.split(":")
    try:
        lo, hi = (float(parts[0]), float(parts[-1])) if eq and name and len(parts) in (1, 2) else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or not (math.isfinite(lo) and math.isfinite(hi)):
        raise argparse.ArgumentTypeError(f"expected NAME=LO:HI with finite numbers, got {spec!r}")
    if lo > hi:
        raise argparse.ArgumentTypeError(f"{name}: the interval [{lo:g}, {hi:g}] is empty (LO > HI)")
    return name, lo, hi


def by_n(table: dict, least: int = 1) -> str:
    return ", ".join(f"{n}-D {table[n]}" for n in sorted(table) if n >= least)


# ---- the options ----------------------------------------------------------------------------

SYSTEM = option("system", help="registered name or path/to/file.py:NAME")
JSON = option("--json", action="store_true", help="print one JSON object (the text output is rendered from it)")
THREADS = option("--threads", default=None,
                 help="torch threads: N, or auto (default, or SAFEDOA_THREADS): one per core free when the "
                      "command starts, so that a busy core does not stall every parallel operation")
PROFILE = option("--profile", choices=["quick", "paper"], default="quick", help="training profile (default quick)")
SEED = option("--seed", type=int, default=0, help="training seed (default 0)")
OUT = option("--out", required=True)
GRID = option("--grid", type=count(2))
METHOD = option("--method", choices=["direct", "bisection"], default="direct",
                help="direct level search (default) or the paper's bisection with restarts")
TOL = option("--tol", type=float, default=1e-3, help="accuracy of the levels of W_N (default 1e-3)")
FORM = option("--form", choices=["shell", "paper"], default="shell",
              help="certificate form: shell (default; ours: one condition (s), region {W_N <= w2} ∪ {V_P <= c2}) "
                   "or paper (the Proposition's (a), (b), (c))")
WEIGHTS = option("--weights", help="model file (.npz; its P is used if it has one)")
MODEL = option("--model", metavar="PATH", help="model file (.npz)")
C1 = option("--c1", type=float, help="(q)'s inner level")
C2 = option("--c2", type=float, help="the quadratic level: the core {V_P <= c2}")
W1 = option("--w1", type=float, help="the paper form's inner level (--form paper only)")
W2 = option("--w2", type=float, help="the neural level: the core {W_N <= w2}")
EPS = option("--eps", type=float, default=1e-6,
             help="margin of the neural conditions (c), (s): W_N(f(x)) - W_N(x) <= -eps (default 1e-6)")
QUAD_EPS = option("--eps", type=float, default=1e-4, help="margin of (q): V_P(f(x)) - V_P(x) <= -eps (default 1e-4)")
LYAPUNOV = option("--lyapunov", metavar="FILE:NAME",
                  help="a Lyapunov candidate L (a sympy expression in the states, NAME in FILE; default: the "
                       "system's own, if any)")
LYAPUNOV_LEVEL = option("--lyapunov-level", type=float, help="also condition (L) of a Lyapunov core at this level")
WORKERS = option("--workers", type=count(), help="local Dask workers")
SCHEDULER = option("--scheduler", help="the address of an existing Dask scheduler (instead of a local cluster)")

# what a command that searches takes: its budget, its device and its cluster (`add_search`)
MAX_BOXES = option("--max-boxes", type=count(), default=None,
                   help="boxes {per} (default by dimension: " + by_n(DEFAULT_BOXES, 2) + "): the count that bounds "
                        "a search, so that its result does not depend on the machine's speed")
STALL = option("--stall", type=count(0), default=None,
               help="stop a level search once its certified lower bound rises by at most 1e-3 (relative) over this "
                    f"many boxes (default by dimension: {by_n(DEFAULT_STALL)}, none below; 0: no such rule)")
TIME_BUDGET = option("--time-budget", type=count(0, float), default=None,
                     help="seconds {per}, a safety net (default: none); a search it stops says so")
DEVICE = option("--device", choices=["auto", "cpu", "cuda"], default="auto",
                help="where boxes are bounded (auto: CUDA when present)")
PIECES = option("--pieces", type=count(), default=16,
                help="pieces of the box, one task each, on a cluster (default 16; the box limit bounds each)")


def add_search(parser: argparse.ArgumentParser, per: str = "per search") -> None:
    """The options of a command that searches (`common.budget` reads them)."""
    for o in (MAX_BOXES, TIME_BUDGET):
        o.add(parser, help=o.kwargs["help"].format(per=per))
    add(parser, STALL, DEVICE)
    WORKERS.add(parser, help="split each search over a local Dask cluster of N workers")
    SCHEDULER.add(parser, help="split each search over the Dask cluster at this address")
    PIECES.add(parser)


# what a command that builds a system from SYSTEM takes (`common.load`)
BOX = option("--box", help="verification box lo1,hi1,lo2,hi2,... (default: the system's)")
DISTURBANCE = option("--disturbance", type=interval, action="append", metavar="NAME=LO:HI",
                     help="narrow or widen a declared disturbance (NAME=V: the point V; every one a point: the "
                          "system at that point)")
SYSTEM_CHANGES = (BOX, DISTURBANCE)

# what a command that reads a certificate takes (`common.given`)
CERTIFICATE = option("certificate", help="CERT.json, as certify wrote it")
TIED_SYSTEM = option("--system", metavar="FILE:NAME",
                     help="tie the certificate to this system (a registered name or a file, which is then loaded: "
                          "your choice): refused unless the certificate states the same f, g, L and dt; a "
                          "certificate without a statement is read as stating it")
TIED_LYAPUNOV = option("--lyapunov", metavar="FILE:NAME",
                       help="tie the certificate's Lyapunov candidate L to the one NAME in FILE defines")
CERTIFICATE_MODEL = option("--model", metavar="PATH",
                           help="the model file, where it is not in the certificate's folder (default: as recorded)")
READS_A_CERTIFICATE = (CERTIFICATE, TIED_SYSTEM, TIED_LYAPUNOV, CERTIFICATE_MODEL)
POINTS = option("points", help="POINTS.npy: states, an array of shape (k, n)")

# the growth (certify)
CELLS_OPTION = option("--cells", type=count(),
                      help=f"grid cells of the growth, in all (default by dimension: {by_n(CELLS)})")
QUAD_MAX_BOXES = option("--quad-max-boxes", type=count(), default=None,
                        help=f"boxes of the quadratic certificate's search (default by dimension: {by_n(QUAD_BOXES, 2)}"
                             "; --max-boxes is the neural levels')")
STEPS = option("--steps", type=count(),
               help="most steps a grown cell may take to reach the region (default max(8, ceil(1.2 / dt)); "
                    "with inputs, the most steps a cell holds its control, 1 in 2-D: a memoryless feedback)")
SPLIT_OPTION = option("--split", type=count(0),
                      help="times the border cells that did not join are split in 2^n children and grown again "
                           f"(default by dimension: {by_n(SPLIT)})")
ORDER = option("--order", type=int, choices=(1, 2), default=1,
               help="Taylor order of the growth's affine form: 2 carries its quadratic terms from step to step "
                    "(tighter, slower; default 1)")
