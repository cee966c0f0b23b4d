"""The neural value function W_N: a tanh MLP, its model file, and plain evaluations.

    W_N(x) = W_k tanh( ... tanh(W_1 tanh(W_0 x + b_0) + b_1) ...) + b_k

(tanh after every hidden layer, a linear output). A model file is an `.npz` holding the
weights as float64 arrays `W0, b0, W1, b1, ..., Wk, bk` (the layout of the paper authors'
files in reference/, which load as they are; their extra `P` is ignored) and,
optionally, `metadata`: one JSON string (system, settings, seed, versions, history, time).
Files are written to a temporary name and renamed, so an interrupted save never leaves a
half-written model. torch is imported by the methods that make or take tensors only, so that
reading a model file (the checker does) needs numpy alone.
"""
from __future__ import annotations

import json
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..base.fileio import atomic_write

if TYPE_CHECKING:  # annotations only: torch is imported where tensors are made
    import torch
    from torch import nn


class ModelFileError(ValueError):
    """A model file that is missing, corrupt, or does not fit the system."""


@dataclass(frozen=True, eq=False)
class MLP:
    """Weights (W_l of shape (out, in)) and biases of a tanh network with a scalar output."""

    weights: tuple
    biases: tuple
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        Ws = tuple(np.asarray(W, dtype=np.float64) for W in self.weights)
        bs = tuple(np.asarray(b, dtype=np.float64).reshape(-1) for b in self.biases)
        object.__setattr__(self, "weights", Ws)
        object.__setattr__(self, "biases", bs)
        if not Ws or len(Ws) != len(bs):
            raise ModelFileError(f"a network needs as many biases as weight matrices, got {len(Ws)} and {len(bs)}")
        for l, (W, b) in enumerate(zip(Ws, bs)):
            if W.ndim != 2 or W.shape[0] != b.shape[0]:
                raise ModelFileError(f"layer {l}: W{l} {W.shape} does not match b{l} {b.shape}")
            if l and W.shape[1] != Ws[l - 1].shape[0]:
                raise ModelFileError(f"layer {l}: W{l} takes {W.shape[1]} inputs, layer {l - 1} gives {Ws[l - 1].shape[0]}")
            if not (np.all(np.isfinite(W)) and np.all(np.isfinite(b))):
                raise ModelFileError(f"layer {l}: non-finite weights")
        if Ws[-1].shape[0] != 1:
            raise ModelFileError(f"the output layer must have one output, W{len(Ws) - 1} has {Ws[-1].shape[0]}")

    @property
    def n(self) -> int:
        return self.weights[0].shape[1]

    @property
    def hidden(self) -> tuple:
        return tuple(W.shape[0] for W in self.weights[:-1])

    # evaluation -------------------------------------------------------------------------
    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """W_N at a batch of points (batch, n) -> (batch,), in the dtype and device of x."""
        import torch

        h = x
        for l, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ torch.as_tensor(W, dtype=x.dtype, device=x.device).T + torch.as_tensor(b, dtype=x.dtype, device=x.device)
            if l < len(self.weights) - 1:
                h = torch.tanh(h)
        return h[:, 0]

    def point(self, x) -> float:
        """W_N at one point in plain numpy float64 (the re-check of counterexamples)."""
        h = np.asarray(x, dtype=np.float64)
        for l, (W, b) in enumerate(zip(self.weights, self.biases)):
            h = W @ h + b
            if l < len(self.weights) - 1:
                h = np.tanh(h)
        return float(h[0])

    def module(self, dtype=None) -> "nn.Sequential":
        """A torch module with these weights (for training and for bound propagation), in
        `dtype` (default torch.float64)."""
        import torch
        from torch import nn

        dtype = torch.float64 if dtype is None else dtype
        layers = []
        for l, (W, b) in enumerate(zip(self.weights, self.biases)):
            lin = nn.Linear(W.shape[1], W.shape[0]).to(dtype)
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(W))
                lin.bias.copy_(torch.from_numpy(b))
            layers.append(lin)
            if l < len(self.weights) - 1:
                layers.append(nn.Tanh())
        return nn.Sequential(*layers)

    @classmethod
    def from_module(cls, module: "nn.Sequential", metadata: dict | None = None) -> "MLP":
        from torch import nn

        lins = [m for m in module if isinstance(m, nn.Linear)]
        return cls(tuple(m.weight.detach().cpu().double().numpy().copy() for m in lins),
                   tuple(m.bias.detach().cpu().double().numpy().copy() for m in lins), dict(metadata or {}))

    # files ------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write W0, b0, ..., metadata to `path` atomically (temporary file, then rename)."""
        path = Path(path)
        arrays = {f"W{l}": W for l, W in enumerate(self.weights)} | {f"b{l}": b for l, b in enumerate(self.biases)}
        arrays["metadata"] = np.array(json.dumps(self.metadata, default=_jsonable))
        return atomic_write(path, lambda fh: np.savez(fh, **arrays))


def _jsonable(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, Path):
        return str(v)
    raise TypeError(f"not JSON serialisable: {type(v).__name__}")


_KEY = re.compile(r"^([Wb])(\d+)$")


def load_model(path, n: int | None = None) -> MLP:
    """Read a model file; `n` (the system's dimension) is checked against the input layer."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise ModelFileError(f"model file {path} is not a readable .npz file ({exc})") from None
    layers = {}
    for key, value in arrays.items():
        m = _KEY.match(key)
        if m:
            layers.setdefault(int(m.group(2)), {})[m.group(1)] = value
    if not layers:
        raise ModelFileError(f"model file {path} holds no W0, b0, ... arrays (keys: {', '.join(arrays) or 'none'})")
    count = max(layers) + 1
    missing = [f"{k}{l}" for l in range(count) for k in "Wb" if k not in layers.get(l, {})]
    if missing:
        raise ModelFileError(f"model file {path} lacks {', '.join(missing)}")
    metadata = {}
    if "metadata" in arrays:
        try:
            metadata = json.loads(str(arrays["metadata"]))
        except json.JSONDecodeError as exc:
            raise ModelFileError(f"model file {path}: metadata is not valid JSON ({exc})") from None
    try:
        mlp = MLP(tuple(layers[l]["W"] for l in range(count)), tuple(layers[l]["b"] for l in range(count)), metadata)
    except ModelFileError as exc:
        raise ModelFileError(f"model file {path}: {exc}") from None
    if n is not None and mlp.n != n:
        raise ModelFileError(f"model file {path} takes {mlp.n} inputs, the system has {n} states")
    return mlp
