"""The certificate file, written: a statement and its evidence, three files side by side.

- CERT.json: the statement (`safedoa.problem.statement`: the system, as data, and its sha256), the
  claim (the form, its levels, the quadratic certificate, the Lyapunov core, the growth) and
  what the evidence holds (`evidence`: leaves per condition, cells, splits);
- CERT.leaves.npz: the leaf boxes of every condition and the grown cells (its sha256 in the
  JSON);
- the model W_N (`model_file`, its sha256 in the JSON), beside the JSON: `write_certificate`
  copies a model that lies elsewhere to CERT.model.npz, so that the folder is all a reviewer
  needs.

Reading one back, within limits, is the checker's (`safedoa.check.reader.read_certificate`),
for `safedoa check`, `member`, `plot` and `region.load_region` alike.
"""
from __future__ import annotations

import hashlib
import io
import json
import shutil
from pathlib import Path

import numpy as np

from ..base.fileio import atomic_write
from ..check.reader import sha256
from ..problem.schema import FORMAT, Certificate


def write_certificate(cert: Certificate, leaves: dict, out) -> Path:
    """CERT.json, its leaf boxes (and grown cells: index, round, steps, splits) in
    CERT.leaves.npz, and its model beside it (see the module docstring), each written to a
    temporary file and renamed, the JSON last. The JSON records the files relative to its
    folder, their sha256 and what they hold (`evidence`)."""
    out = Path(out)
    cert = dict(cert)
    evidence = {"leaves": {}, "cells": 0, "splits": 0}
    if leaves:
        leaves_path = out.with_name(out.stem + ".leaves.npz")
        arrays = {}
        for k, v in leaves.items():
            names = ("index", "round", "steps", "splits", "control") if k == "cells" else ("lo", "hi", "kind")
            arrays |= {f"{k}_{name}": a for name, a in zip(names, v)}
            if k == "cells":
                evidence["cells"] = int(len(v[0]))
                evidence["splits"] = int(np.max(v[3], initial=0)) if len(v) > 3 and v[3] is not None else 0
            else:
                evidence["leaves"][k] = int(len(v[0]))
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write(leaves_path, lambda fh: fh.write(buf.getvalue()))
        cert["leaves_file"] = leaves_path.name
        cert["leaves_sha256"] = hashlib.sha256(buf.getvalue()).hexdigest()
    cert["evidence"] = evidence
    if cert.get("model_file"):
        model = _beside(Path(cert["model_file"]), out)
        cert["model_file"] = model.relative_to(out.parent.resolve()).as_posix()
        cert["model_sha256"] = sha256(model)
    cert["format"] = FORMAT
    text = json.dumps(cert, indent=1, default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v))
    atomic_write(out, lambda fh: fh.write(text.encode()))
    return out


def _beside(model: Path, out: Path) -> Path:
    """The model file inside the certificate's folder: itself where it is there, else a copy
    at CERT.model.npz."""
    folder, model = out.parent.resolve(), model.resolve()
    if model.is_relative_to(folder):
        return model
    copy = folder / f"{out.stem}.model.npz"
    if not (copy.is_file() and sha256(copy) == sha256(model)):
        with open(model, "rb") as src:
            atomic_write(copy, lambda fh: shutil.copyfileobj(src, fh))
    return copy
