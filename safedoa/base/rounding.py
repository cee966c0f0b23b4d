"""The engine's floating-point error bounds, in one place (torch tensors, float64).

IEEE +, - and * round to nearest: each result is within half an ulp of the exact one, so
moving an endpoint one ulp outward per operation covers it (`ulp`). A sum of k non-negative
floats computed in floats errs by at most (k - 1) 2^-53 times the exact sum; `sum_bound`
takes a generous (2k + 8) 2^-52 relative and a 1e-300 absolute margin (for subnormal
results), so that its own rounding is covered too. The checker (`safedoa.check.intervals`)
has its own, in numpy, on purpose: it shares no code with the engine.
"""
from __future__ import annotations

import math

import torch

U = 2.0 ** -52  # a relative error bound of one rounding, with a factor 2 to spare
TINY = 1e-300  # an absolute margin above the subnormal range

_NEG, _POS = torch.tensor(-math.inf, dtype=torch.float64), torch.tensor(math.inf, dtype=torch.float64)


def ulp(lo, hi, k: int = 1):
    """Round outward by k units in the last place: covers k correctly rounded operations
    (IEEE +, -, * round to nearest, an error of at most half an ulp each)."""
    for _ in range(k):
        lo, hi = torch.nextafter(lo, _NEG.to(lo)), torch.nextafter(hi, _POS.to(hi))
    return lo, hi


def sum_bound(x, k: int):
    """Above a sum of at most 2k + 8 non-negative floats computed in floats, whose float value
    is `x`."""
    return x * (1 + (2 * k + 8) * U) + TINY
