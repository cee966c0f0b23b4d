"""Benchmark: our CROWN for tanh networks (`netbounds.crown_tanh`) against bound-propagation's,
on random boxes of three widths: microseconds per box, mean widths next to interval bounds,
and a sampled soundness check.

    .venv/bin/python benchmarks/crown.py [--models van_der_pol.npz ...] [--boxes 4096]

Default models: the authors' networks in ../shared/reference (those present). Run it alone.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from safedoa.enclosures.netbounds import _Tensors, crown_bounds, crown_tanh, network_interval
from safedoa.enclosures.network import load_model

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=[str(p) for p in sorted(REFERENCE.glob("*.npz"))])
    ap.add_argument("--boxes", type=int, default=4096)
    args = ap.parse_args(argv)
    from bound_propagation import BoundModelFactory

    gen = torch.Generator().manual_seed(0)
    print(f"# torch {torch.__version__}, {torch.get_num_threads()} threads, {args.boxes} boxes per width")
    for path in args.models:
        mlp = load_model(path)
        T, n = _Tensors.of(mlp), mlp.n
        bm = BoundModelFactory().build(mlp.module())
        for w in (0.01, 0.1, 0.5):
            lo = torch.rand(args.boxes, n, generator=gen, dtype=torch.float64) * 3 - 1.5
            hi = lo + w
            t = time.perf_counter()
            bl, bu = crown_bounds(bm, lo, hi)
            t_bp = time.perf_counter() - t
            t = time.perf_counter()
            ol, ou = crown_tanh(T, lo, hi)
            t_own = time.perf_counter() - t
            il, iu, _, _ = network_interval(T, lo, hi, gradient=False)
            x = lo[:, None] + (hi - lo)[:, None] * torch.rand(args.boxes, 64, n, generator=gen, dtype=torch.float64)
            with torch.no_grad():
                v = mlp(x.reshape(-1, n)).reshape(args.boxes, 64)
            sound = bool((v >= ol[:, None]).all() and (v <= ou[:, None]).all())
            us = lambda s: 1e6 * s / args.boxes  # noqa: E731
            print(f"{Path(path).stem:12s} width {w:<5} ours {us(t_own):6.1f} us/box, bound-propagation {us(t_bp):6.1f}; "
                  f"mean bound width ours {float((ou - ol).mean()):.3e}, bound-propagation {float((bu - bl).mean()):.3e}, "
                  f"interval {float((iu - il).mean()):.3e}; ours encloses 64 samples per box: {sound}", flush=True)


if __name__ == "__main__":
    main()
