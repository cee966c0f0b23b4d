"""What the CPU kernels change, and what pinning them costs (safedoa.base.kernels).

Trains chapter 6's quick network (`safedoa train van_der_pol`, seed 0, one thread) in a new
process per setting and prints a hash of its weights, the kernels its model file records
and the training's seconds; then hashes numpy's float64 and float32 sin, cos, exp and tanh of
10^6 points on each dispatch target numpy has on this machine. Equal hashes: the same bits.

    .venv/bin/python benchmarks/kernels.py [--repeat 1]
"""
import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ELSEWHERE = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "AUTO", "NPY_DISABLE_CPU_FEATURES": "X86_V3",
             "OPENBLAS_CORETYPE": "Nehalem"}
SETTINGS = {"pinned (default)": {}, "pinned, asked for other kernels": ELSEWHERE,
            "native": {"SAFEDOA_KERNELS": "native"},
            "native, other kernels": ELSEWHERE | {"SAFEDOA_KERNELS": "native"},
            "native, MKL_CBWR=AVX2": {"SAFEDOA_KERNELS": "native", "MKL_CBWR": "AVX2"}}
UFUNCS = ("sin", "cos", "exp", "tanh")


def digest(*arrays) -> str:
    return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()[:8]


def train(environ: dict, folder: Path) -> tuple[str, dict, float]:
    from safedoa.base import kernels
    from safedoa.enclosures.network import load_model

    out = folder / "w.npz"
    env = {k: v for k, v in os.environ.items() if k not in kernels.PINNED and k != kernels.OPT_OUT} | environ
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "safedoa", "train", "van_der_pol", "--out", out, "--threads", "1"],
                   env=env, check=True, capture_output=True)
    seconds = time.perf_counter() - start
    mlp = load_model(out, 2)
    return digest(*mlp.weights, *mlp.biases), mlp.metadata["kernels"], seconds


UFUNC_SCRIPT = """
import hashlib, json, numpy as np
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
x = np.random.default_rng(0).uniform(-20, 20, 1_000_000)
h = {f"{u}/{t.__name__}": hashlib.sha256(getattr(np, u)(x.astype(t)).tobytes()).hexdigest()[:8]
     for u in %r for t in (np.float64, np.float32)}
print(json.dumps([[t for t in __cpu_dispatch__ if __cpu_features__.get(t)], h]))
"""


def ufuncs(disabled: str) -> tuple[list, dict]:
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"} | {"NPY_DISABLE_CPU_FEATURES": disabled}
    out = subprocess.run([sys.executable, "-c", UFUNC_SCRIPT % (UFUNCS,)], env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="trainings per setting (the seconds' median)")
    args = ap.parse_args(argv)
    print("chapter 6's quick network, by the kernels the environment asks for:")
    with tempfile.TemporaryDirectory() as tmp:
        for label, environ in SETTINGS.items():
            runs = [train(environ, Path(tmp)) for _ in range(args.repeat)]
            hashes = sorted({h for h, _, _ in runs})
            k = runs[0][1]
            print(f"  {label:34s} weights {','.join(hashes)}  torch {k['torch']:7s} MKL {k['mkl_cbwr']:10s} "
                  f"numpy {k['numpy']:8s} {np.median([s for _, _, s in runs]):6.1f} s")
    print("numpy's loops, by its dispatch target (hashes of f(x), 10^6 points):")
    targets = ufuncs("")[0]
    for i in range(len(targets), -1, -1):
        enabled, h = ufuncs(" ".join(targets[i:]))
        print(f"  {(enabled[-1] if enabled else 'baseline'):9s} " + " ".join(f"{k}:{v}" for k, v in h.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
