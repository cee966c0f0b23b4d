"""The certificate file: a statement and its evidence, written and read back within limits.

A certificate is three files side by side:

- CERT.json: the statement (`safedoa.statement`: the system, as data, and its sha256), the
  claim (the form, its levels, the quadratic certificate, the Lyapunov core, the growth) and
  what the evidence holds (`evidence`: leaves per condition, cells, splits);
- CERT.leaves.npz: the leaf boxes of every condition and the grown cells (its sha256 in the
  JSON);
- the model W_N (`model_file`, its sha256 in the JSON), beside the JSON: `write_certificate`
  copies a model that lies elsewhere to CERT.model.npz, so that the folder is all a reviewer
  needs.

`read_certificate` reads one back for `safedoa check`, `member`, `plot` and
`region.load_region`: it rebuilds the statement from its data (no file the certificate names
is imported), checks the statement's digest and every file's sha256, resolves every path
relative to the certificate's folder (a path that leads outside it is refused unless the
caller passes that file), and refuses a certificate whose evidence claims more than the fixed
limits below, or more than its files hold, before any array is loaded.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .fileio import atomic_write
from .statement import Statement, StatementError

FORMAT = "safedoa-certificate/2"  # what a certificate file's "format" says (1: before statements)
MAX_JSON_BYTES = 64 * 2**20       # a certificate's JSON file
MAX_LEAVES = 200_000_000          # leaf boxes of one condition
MAX_CELLS = 200_000_000           # grown cells
MAX_SPLITS = 8                    # times a border cell is split (2^(n s) children)


class CertificateError(ValueError):
    """A certificate file that cannot be read as one, or that does not match what it claims."""


class NotACertificate(CertificateError):
    """A file that is not a certificate at all: not JSON, not an object, or without its fields."""


@dataclass(frozen=True)
class Certificate:
    """A certificate read back: its JSON (`data`), its statement, and its files, checked."""

    path: Path | None
    data: dict
    statement: Statement
    model: Path | None  # None: a certificate without a network (no neural core)
    leaves: Path | None

    @property
    def lyapunov(self) -> dict | None:
        """The Lyapunov core it claims ({"level": ..., ...}, a finite level), or None."""
        ly = self.data.get("lyapunov")
        return ly if isinstance(ly, dict) and math.isfinite(ly.get("level", -math.inf)) else None

    def arrays(self) -> dict:
        """The leaf boxes and cells of CERT.leaves.npz (no pickles), by name."""
        if self.leaves is None:
            return {}
        try:
            with np.load(self.leaves, allow_pickle=False) as z:
                return {k: np.array(z[k]) for k in z.files}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise CertificateError(f"the leaves file {self.leaves} could not be read "
                                   f"({type(exc).__name__}: {exc})") from None


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ---- writing --------------------------------------------------------------------------------

def write_certificate(cert: dict, leaves: dict, out) -> Path:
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
            names = ("index", "round", "steps", "splits") if k == "cells" else ("lo", "hi", "kind")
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


# ---- reading --------------------------------------------------------------------------------

def read_json(path) -> dict:
    """A certificate's JSON object, within `MAX_JSON_BYTES`; one-line errors."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"certificate {path} does not exist")
    size = path.stat().st_size
    if size > MAX_JSON_BYTES:
        raise NotACertificate(f"certificate {path} is {size} bytes, more than the limit {MAX_JSON_BYTES}")
    try:
        data = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise NotACertificate(f"certificate {path} is not valid JSON ({exc})") from None
    except RecursionError:
        raise NotACertificate(f"certificate {path} is nested too deeply to be a certificate") from None
    if not isinstance(data, dict):
        raise NotACertificate(f"certificate {path} is not a JSON object: not a safedoa certificate")
    return data


def read_certificate(cert, given: Statement | None = None, model=None) -> Certificate:
    """The certificate `cert` (a path, or the dict `certify` returned) with its statement,
    checked (module docstring). `given`: a statement the reviewer ties it to (`safedoa check
    --system`): it must state what the certificate's statement does, and it stands in for
    the statement of a certificate written before certificates carried one. `model`: the
    model file, where the reviewer passes it (it may then lie anywhere)."""
    path = None if isinstance(cert, dict) else Path(cert)
    data = cert if path is None else read_json(path)
    name = f"certificate {path}" if path is not None else "the certificate"
    missing = [k for k in ("model_file", "P", "c2_quadratic", "w2") if k not in data]
    if missing:
        raise NotACertificate(f"{name} lacks {', '.join(missing)}: not a safedoa certificate")
    statement = _statement(data, name, given)
    folder = path.parent if path is not None else None
    if data["model_file"] is None and model is None:  # no network: nothing neural may be claimed
        if data.get("verified"):
            raise CertificateError(f"{name} claims verified neural levels and names no model file")
        model_path = None
    else:
        model_path = _resolve(folder, data["model_file"], model, "model file", "--model")
    leaves = None
    if data.get("leaves_file") is not None:
        leaves = _resolve(folder, data["leaves_file"], None, "leaves file", None)
    for file, key in ((model_path, "model_sha256"), (leaves, "leaves_sha256")):
        if file is None or key not in data:
            continue
        if not file.is_file():
            raise CertificateError(f"{file} is missing")
        if sha256(file) != data[key]:
            raise CertificateError(f"{file} does not match the certificate's hash")
    if leaves is not None:
        _check_evidence(data, leaves, statement.n, len(statement.disturbances))
    out = Certificate(path, data, statement, model_path, leaves)
    if out.lyapunov and statement.lyapunov is None:
        raise CertificateError(f"{name} claims a Lyapunov core, and its statement has no Lyapunov candidate L")
    return out


def _statement(data: dict, name: str, given: Statement | None) -> Statement:
    if "statement" not in data:
        if given is None:
            raise CertificateError(
                f"{name} carries no statement of what it proves (written before format {FORMAT}): "
                "re-run safedoa certify, or pass --system FILE:NAME to accept that file as its statement")
        return given
    try:
        statement = Statement.of_json(data["statement"])
    except StatementError as exc:
        raise CertificateError(f"{name}: its statement is refused: {exc}") from None
    if data.get("statement_sha256") != statement.digest:
        raise CertificateError(f"{name}: the statement does not match its digest statement_sha256 "
                               "(changed after certify wrote it)")
    if given is not None:
        why = statement.mismatch(given)
        if why:
            raise CertificateError(f"{name} does not state the given system: {why}")
    return statement


def _resolve(folder: Path | None, recorded, passed, what: str, option: str | None) -> Path:
    """The file a certificate names: `passed` where the caller passes it, else `recorded`
    relative to the certificate's folder, refused where it leads outside it."""
    if passed is not None:
        return Path(passed)
    if not isinstance(recorded, str) or not recorded:
        raise CertificateError(f"the certificate's {what} is not a file name")
    if folder is None:  # a dict from certify in this process: its paths are the caller's own
        return Path(recorded)
    file = (folder / recorded).resolve()
    if not file.is_relative_to(folder.resolve()):
        raise CertificateError(f"the {what} {recorded} lies outside the certificate's folder {folder}"
                               + (f": pass it with {option} PATH to accept it" if option else ""))
    return file


def _check_evidence(data: dict, leaves: Path, n: int, p: int = 0) -> None:
    """The arrays of the leaves file (their headers only) against the limits and against what
    the certificate claims they hold, before any of them is loaded. With p disturbances the
    leaves are boxes of X x Theta (n + p columns)."""
    shapes = _npz_shapes(leaves)
    claims = data.get("evidence") or {}
    claimed = claims.get("leaves", {})
    if not isinstance(claimed, dict) or any(type(v) is not int or not 0 <= v <= MAX_LEAVES for v in claimed.values()):
        raise CertificateError(f"the certificate claims leaf counts beyond the limit {MAX_LEAVES} a condition")
    cells, splits = claims.get("cells", 0), claims.get("splits", 0)
    if type(cells) is not int or not 0 <= cells <= MAX_CELLS:
        raise CertificateError(f"the certificate claims {cells!r} cells, beyond the limit {MAX_CELLS}")
    if type(splits) is not int or not 0 <= splits <= MAX_SPLITS:
        raise CertificateError(f"the certificate claims {splits!r} splits, beyond the limit {MAX_SPLITS}")
    growth = data.get("growth")
    if isinstance(growth, dict) and not (type(growth.get("split", 0)) is int and 0 <= growth.get("split", 0) <= MAX_SPLITS):
        raise CertificateError(f"the certificate's growth splits cells more than the limit {MAX_SPLITS} times")
    for key, shape in shapes.items():
        part, _, field = key.rpartition("_")
        rows = shape[0] if shape else 0
        limit = MAX_CELLS if part == "cells" else MAX_LEAVES
        cols = n + p  # every condition's leaves are boxes of X x Theta
        if rows > limit or (field in ("lo", "hi") and (len(shape) != 2 or shape[1] != cols)):
            raise CertificateError(f"the leaves file's {key} has shape {shape}, beyond the limits "
                                   f"({limit} rows, {cols} columns for boxes)")
        expect = cells if part == "cells" else claimed.get(part)
        if claims and expect is not None and rows != expect:
            raise CertificateError(f"the leaves file's {key} holds {rows} rows, the certificate claims {expect}")


def _npz_shapes(path: Path) -> dict:
    """{array name: shape} of an .npz, from each array's header alone."""
    out, objects = {}, []
    try:
        with zipfile.ZipFile(path) as z:
            for info in z.infolist():
                with z.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read(fh)
                name = os.path.splitext(info.filename)[0]
                out[name] = tuple(shape)
                if dtype.hasobject:
                    objects.append(name)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise CertificateError(f"the leaves file {path} could not be read ({type(exc).__name__}: {exc})") from None
    if objects:
        raise CertificateError(f"the leaves file {path} holds objects (pickles) in {', '.join(objects)}: refused")
    return out
