"""The CPU code paths behind every number, fixed so that any x86-64 machine gives the same bits.

torch, MKL, numpy and OpenBLAS each pick kernels for the CPU they run on: AVX-512 loops
where the CPU has them, AVX2 loops elsewhere, and MKL a blocking of its own per CPU family.
The loops add and round in different orders, so a network trained on one machine differs
in its last bits from the same training on another, and every level, share and count that
follows it differs too. Measured on an AVX2 machine (chapter 6's quick network, seed 0):
torch's vectorised kernels at capability "default" instead of "avx2" give other weights;
MKL's default branch and its reproducible branches (MKL_CBWR) give other weights; numpy's
tanh (float64) and float32 sin, cos and exp give other values on its baseline loops than
on its AVX2 ones (benchmarks/kernels.py prints these).

`pin` sets, before they are read, the environment variables that fix each library's choice:

- ``ATEN_CPU_CAPABILITY=avx2``: torch's vectorised kernels (read at their first use);
- ``MKL_CBWR=COMPATIBLE``: MKL, torch's BLAS, on its branch that Intel documents as giving
  the same results on every x86 CPU, Intel's and others' (read at MKL's first call);
- ``MKL_DYNAMIC=FALSE``: MKL keeps the thread count it is given;
- ``ONEDNN_MAX_CPU_ISA=AVX2``: oneDNN, where torch uses it (read at its first use);
- ``NPY_DISABLE_CPU_FEATURES``: numpy's AVX-512 loops off (read when numpy is imported);
- ``OPENBLAS_CORETYPE=Haswell``: numpy's and scipy's OpenBLAS on its AVX2 kernels (read when
  they load).

`import safedoa` calls `pin` before it imports anything else, so a process that imports
safedoa before numpy (the command line, Dask's workers, which inherit the environment, the
book's kernels and the tests) runs on the pinned paths throughout. torch's and MKL's
settings still take effect when torch was imported first; numpy's and OpenBLAS's do not,
and `state` then says so. ``SAFEDOA_KERNELS=native`` leaves every library its own choice.

What was in force is recorded in every model file and certificate (`state`), and a cached
result made under other kernels is made again instead of reused.
"""
from __future__ import annotations

import os
import sys

OPT_OUT = "SAFEDOA_KERNELS"  # "native": pin nothing

PINNED = {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "COMPATIBLE", "MKL_DYNAMIC": "FALSE",
          "ONEDNN_MAX_CPU_ISA": "AVX2", "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
          "OPENBLAS_CORETYPE": "Haswell"}
# numpy reads NPY_DISABLE_CPU_FEATURES and loads OpenBLAS (OPENBLAS_CORETYPE) when it is imported: a pin
# after that is too late for both; whether numpy was there when safedoa was first imported
NUMPY_BEFORE_PIN = "numpy" in sys.modules


def pinned(environ=os.environ) -> bool:
    """Whether `pin` sets the kernels (False where ``SAFEDOA_KERNELS=native``)."""
    return environ.get(OPT_OUT, "").strip().lower() != "native"


def pin(environ=os.environ) -> dict:
    """Set `PINNED` in `environ` (this process's environment, inherited by the processes it
    starts), unless ``SAFEDOA_KERNELS=native``; returns what was set."""
    if not pinned(environ):
        return {}
    environ.update(PINNED)
    return dict(PINNED)


def numpy_loops() -> str:
    """The highest of numpy's dispatch targets enabled in this process ("X86_V3": AVX2,
    "X86_V4": AVX-512), or "baseline"."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    enabled = [t for t in __cpu_dispatch__ if __cpu_features__.get(t)]
    return enabled[-1] if enabled else "baseline"


def state() -> dict:
    """The kernels in force in this process, as a model file or certificate records them:
    torch's CPU capability, MKL's branch, numpy's loops, and whether numpy was loaded before
    the pin could reach it (`late`: ["numpy"], whose loops and OpenBLAS are then the
    machine's own)."""
    import torch

    return {"pinned": pinned(), "torch": torch.backends.cpu.get_cpu_capability(),
            "mkl_cbwr": os.environ.get("MKL_CBWR", "AUTO"), "numpy": numpy_loops(),
            "openblas": os.environ.get("OPENBLAS_CORETYPE", "auto"),
            "late": ["numpy"] if pinned() and NUMPY_BEFORE_PIN else []}


def key() -> dict:
    """What decides the numbers, as a cache key compares it: torch's capability, MKL's branch
    and numpy's loops in force (the same whether the pin or the machine chose them)."""
    s = state()
    return {k: s[k] for k in ("torch", "mkl_cbwr", "numpy")}
