"""The reader: a certificate's files read back within limits, and its claim typed.

A certificate is three files side by side (`safedoa.certificates.certfile` writes them):

- CERT.json: the statement (`safedoa.problem.statement`: the system, as data, and its sha256), the
  claim (the form, its levels, the quadratic certificate, the Lyapunov core, the growth) and
  what the evidence holds (`evidence`: leaves per condition, cells, splits);
- CERT.leaves.npz: the leaf boxes of every condition and the grown cells (its sha256 in the
  JSON);
- the model W_N (`model_file`, its sha256 in the JSON), beside the JSON.

`read_certificate` reads one back for `safedoa check`, `member`, `plot` and
`region.load_region`, bounded by construction: every file is opened once, refused unless it
is a regular file (a FIFO, a device, a directory are not read), its size read before its
content and held to a limit; the statement is rebuilt from its data within the limits of
`safedoa.problem.statement` (no file the certificate names is imported) and its digest checked; every
file's sha256 is checked; every path resolves inside the certificate's folder unless the
caller passes that file; the arrays of an .npz are measured from their headers (shapes,
dtypes, total bytes) before any is loaded; and every field the claim reads is type-checked
into a `Claim`. What is refused here raises `NotACertificate` (the command line: one line,
exit 2); a certificate that reads but does not match what it says (a hash, a statement it is
tied to) raises `CertificateError` (INVALID). The relations between the numbers are the
obligations' (`obligations`), not the reader's.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..problem import schema
from ..problem.schema import FORMAT
from ..problem.statement import Statement, StatementError

MAX_JSON_BYTES = 64 * 2**20       # a certificate's JSON file
MAX_FILE_BYTES = 2**31            # a leaves or model file, as stored
MAX_ARRAY_BYTES = 2**30           # the arrays of one .npz, all together, once loaded
MAX_LEAVES = 200_000_000          # leaf boxes of one condition
MAX_CELLS = 200_000_000           # grown cells
MAX_SPLITS = 8                    # times a border cell is split (2^(n s) children)
MAX_FINE_CELLS = 2**27            # cells of the growth's finest grid, prod(shape) 2^(n D)
MAX_STEPS = 100_000               # a grown cell's horizon


class CertificateError(ValueError):
    """A certificate file that cannot be read as one, or that does not match what it claims."""


class NotACertificate(CertificateError):
    """A file that is not a certificate: not a regular file, beyond the limits, not JSON, not
    an object, without its fields, or with a field of the wrong type."""


def printable(text) -> str:
    """`text` with its control characters (escape bytes, newlines, DEL, C1) shown as \\xNN:
    what a certificate names is printed so, never raw."""
    return "".join(c if c.isprintable() else f"\\x{ord(c):02x}" if ord(c) < 256 else f"\\u{ord(c):04x}"
                   for c in str(text))


# ---- files ----------------------------------------------------------------------------------

def open_regular(path, limit: int, what: str):
    """`path` opened for reading (binary), refused unless it is a regular file of at most
    `limit` bytes: the kind and size are read from the open descriptor (`fstat`) before any
    content, and the open does not wait on a FIFO (O_NONBLOCK)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise FileNotFoundError(f"{what} {printable(path)} does not exist") from None
    except OSError as exc:
        raise NotACertificate(f"{what} {printable(path)} could not be opened ({exc.strerror})") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise NotACertificate(f"{what} {printable(path)} is not a regular file: not read")
    if st.st_size > limit:
        os.close(fd)
        raise NotACertificate(f"{what} {printable(path)} is {st.st_size} bytes, more than the limit {limit}")
    return os.fdopen(fd, "rb")


def sha256(path, limit: int = MAX_FILE_BYTES) -> str:
    """The sha256 of the regular file `path` (at most `limit` bytes)."""
    h = hashlib.sha256()
    with open_regular(path, limit, "file") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_json(path) -> dict:
    """A certificate's JSON object, within `MAX_JSON_BYTES`; one-line errors."""
    path = Path(path)
    with open_regular(path, MAX_JSON_BYTES, "certificate") as fh:
        raw = fh.read(MAX_JSON_BYTES + 1)
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise NotACertificate(f"certificate {printable(path)} is not valid JSON ({exc})") from None
    except RecursionError:
        raise NotACertificate(f"certificate {printable(path)} is nested too deeply to be a certificate") from None
    if not isinstance(data, dict):
        raise NotACertificate(f"certificate {printable(path)} is not a JSON object: not a safedoa certificate")
    return data


def npz_arrays(path, what: str, limit: int = MAX_ARRAY_BYTES) -> dict:
    """{name: (shape, dtype)} of the .npz `path`, from each array's header alone, refused
    where it holds objects (pickles), an array of another kind than bool, number or text,
    or more than `limit` bytes in all once loaded."""
    out, total = {}, 0
    try:
        with open_regular(path, MAX_FILE_BYTES, what) as raw, zipfile.ZipFile(raw) as z:
            for info in z.infolist():
                with z.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read(fh)
                name = os.path.splitext(info.filename)[0]
                if dtype.hasobject:
                    raise NotACertificate(f"the {what} {printable(path)} holds objects (pickles) in {name}: refused")
                if dtype.kind not in "biufU" or dtype.subdtype is not None:
                    raise NotACertificate(f"the {what} {printable(path)} holds {name} of dtype {dtype}: "
                                          "only booleans, numbers and text are read")
                out[name] = (tuple(int(k) for k in shape), dtype)
                total += math.prod(out[name][0]) * dtype.itemsize
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, NotImplementedError) as exc:
        if isinstance(exc, NotACertificate):
            raise
        raise NotACertificate(f"the {what} {printable(path)} could not be read ({type(exc).__name__}: "
                              f"{printable(exc)})") from None
    if total > limit:
        raise NotACertificate(f"the {what} {printable(path)} holds {total} bytes of arrays once loaded, "
                              f"more than the limit {limit}")
    return out


def load_npz(path, what: str) -> dict:
    """The arrays of the .npz `path` (measured first, `npz_arrays`; no pickles), by name."""
    npz_arrays(path, what)
    try:
        with open_regular(path, MAX_FILE_BYTES, what) as fh, np.load(fh, allow_pickle=False) as z:
            return {k: np.array(z[k]) for k in z.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise NotACertificate(f"the {what} {printable(path)} could not be read "
                              f"({type(exc).__name__}: {printable(exc)})") from None


# ---- the claim, typed -----------------------------------------------------------------------

EVIDENCE_OF = (("P", "P"), ("c1", "quadratic levels"), ("c2_quadratic", "quadratic levels"),
               ("quadratic.eps", "quadratic margin"), ("quadratic.B_radius", "closed form"),
               ("quadratic.theta", "disturbances"), ("quadratic", "(q)"), ("verified", "form"), ("form", "form"),
               ("c2", "neural levels"), ("w1", "neural levels"), ("w2", "neural levels"), ("eps", "neural margin"),
               ("lyapunov", "Lyapunov core"), ("growth.controls", "controls"), ("growth", "growth grid"),
               ("control", "feedback"))  # field -> the obligation it is evidence of

def _number(value, where: str, optional: bool = False) -> float | None:
    """A JSON number as a float (inf and NaN kept: finiteness is an obligation), None where
    `optional`; anything else (a string, a bool, a list) refused."""
    if value is None and optional:
        return None
    if value is None:
        raise NotACertificate(f"{where} is missing")
    if type(value) not in (int, float):
        raise NotACertificate(f"{where} is {printable(_short(value))}, not a number")
    try:
        return float(value)
    except OverflowError:
        raise NotACertificate(f"{where} is an integer beyond the floats") from None


def _integer(value, where: str, lo: int, hi: int) -> int:
    if type(value) is not int or not lo <= value <= hi:
        raise NotACertificate(f"{where} is {printable(_short(value))}, not an integer from {lo} to {hi}")
    return value


def _vector(value, n: int, where: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != n:
        raise NotACertificate(f"{where} is not a list of {n} numbers")
    return np.array([_number(v, f"{where}[{i}]") for i, v in enumerate(value)], float)


def _object(data: dict, key: str, where: str, optional: bool = False) -> dict | None:
    value = data.get(key)
    if value is None and optional:
        return None
    if not isinstance(value, dict):
        raise NotACertificate(f"{where}{key} is {printable(_short(value))}, not an object")
    return value


def _controls(value, m: int) -> np.ndarray | None:
    """The growth's candidate controls (k, m) with m inputs (required then), else None."""
    if not m:
        if value is not None:
            raise NotACertificate("growth.controls is recorded, and the statement has no inputs")
        return None
    if not (isinstance(value, list) and 0 < len(value) <= 2**16 and all(isinstance(u, list) and len(u) == m for u in value)):
        raise NotACertificate(f"growth.controls is not a list of 1 to 65536 controls of {m} numbers")
    return np.array([[_number(v, f"growth.controls[{i}]") for v in u] for i, u in enumerate(value)], float)


def _short(v) -> str:
    text = json.dumps(v) if isinstance(v, (str, int, float, bool, type(None))) else type(v).__name__
    return text if len(text) <= 40 else text[:37] + "..."


@dataclass(frozen=True)
class Lyapunov:
    """The Lyapunov core a certificate claims: {x in X : L(x) <= level}, decrease margin eps."""

    level: float
    eps: float


@dataclass(frozen=True)
class GrowthClaim:
    """The growth a certificate claims: a grid of `shape` over X (lo, hi: as recorded), cells
    of horizons 1..`steps`, split at most `split` times, enclosures `affine` of `order`."""

    shape: tuple
    lo: np.ndarray
    hi: np.ndarray
    steps: int
    split: int
    order: int
    affine: bool
    controls: np.ndarray | None = None  # with m inputs: the candidate controls (k, m) its cells index

    @classmethod
    def of(cls, g: dict, n: int, m: int = 0) -> "GrowthClaim":
        """The growth a certificate's "growth" object (`grow.GrownRegion.summary`) claims for
        n states (and m inputs: its candidate controls), refused (`NotACertificate`) where a
        field has the wrong type, or the finest grid passes `MAX_FINE_CELLS`, before any
        array is made."""
        shape = g.get("shape")
        if not isinstance(shape, list) or len(shape) != n:
            raise NotACertificate(f"growth.shape is not a list of {n} cell counts")
        shape = tuple(_integer(k, f"growth.shape[{i}]", 1, MAX_FINE_CELLS) for i, k in enumerate(shape))
        affine = g.get("affine", False)
        if type(affine) is not bool:
            raise NotACertificate("growth.affine is not true or false")
        out = cls(shape, _vector(g.get("lo"), n, "growth.lo"), _vector(g.get("hi"), n, "growth.hi"),
                  _integer(g.get("steps"), "growth.steps", 1, MAX_STEPS),
                  _integer(g.get("split", 0), "growth.split", 0, MAX_SPLITS),
                  _integer(g.get("order", 1), "growth.order", 1, 2), affine, _controls(g.get("controls"), m))
        if out.fine_cells > MAX_FINE_CELLS:
            raise NotACertificate(f"growth.shape {list(shape)} split {out.split} times is a grid of "
                                  f"{out.fine_cells} cells, more than the limit {MAX_FINE_CELLS}")
        return out

    @property
    def fine_cells(self) -> int:
        """Cells of the finest grid: prod(shape) 2^(n split)."""
        return math.prod(self.shape) << (len(self.shape) * self.split)


@dataclass(frozen=True)
class Claim:
    """Every number a certificate's claim rests on, typed (`Claim.of`); the relations between
    them are `obligations.relations`'. The names are the paper's: P, c1, c2 of Section X-A
    (`c2_quadratic`), c2, w1, w2, eps of Section X-B; `form` "paper" ((a), (b), (c)) or
    "shell" ((s), ours); `theta`: the disturbance box the quadratic certificate records (None:
    none recorded)."""

    P: np.ndarray
    c1: float
    c2_quadratic: float
    quadratic_eps: float
    B_radius: np.ndarray
    theta: list | None
    verified: bool
    form: str
    c2: float | None
    w1: float | None
    w2: float | None
    eps: float | None
    lyapunov: Lyapunov | None
    growth: GrowthClaim | None
    K: np.ndarray | None = None  # with inputs: the core's feedback u = K x (m x n)

    @classmethod
    def of(cls, data: dict, n: int, m: int = 0) -> "Claim":
        """The claim of a certificate's JSON `data` for n states (and m inputs: the feedback K
        is part of it), refused (`NotACertificate`, naming the field) where a field has the
        wrong type or shape."""
        P = data.get("P")
        if not (isinstance(P, list) and len(P) == n and all(isinstance(r, list) and len(r) == n for r in P)):
            raise NotACertificate(f"P is not a list of {n} rows of {n} numbers")
        P = np.array([[_number(v, f"P[{i}][{j}]") for j, v in enumerate(r)] for i, r in enumerate(P)], float)
        q = _object(data, "quadratic", "")
        verified = data.get("verified", False)
        if type(verified) is not bool:
            raise NotACertificate(f"verified is {printable(_short(verified))}, not true or false")
        form = data.get("form", "paper")
        if not isinstance(form, str):
            raise NotACertificate(f"form is {printable(_short(form))}, not a name")
        theta = q.get("theta")
        if theta is not None:  # {"Theta": [[name, lo, hi], ...], ...}
            theta = theta.get("Theta") if isinstance(theta, dict) else None
            if not (isinstance(theta, list) and all(isinstance(t, list) and len(t) == 3 and isinstance(t[0], str)
                                                    for t in theta)):
                raise NotACertificate("quadratic.theta.Theta is not a list of [name, lo, hi]")
            theta = [[t[0], _number(t[1], "quadratic.theta"), _number(t[2], "quadratic.theta")] for t in theta]
        ly = _object(data, "lyapunov", "", optional=True)
        if ly is not None:
            level = _number(ly.get("level"), "lyapunov.level")
            ly = None if level == -math.inf else Lyapunov(level, _number(ly.get("eps"), "lyapunov.eps"))
        g = _object(data, "growth", "", optional=True)
        g = None if g is None else GrowthClaim.of(g, n, m)
        K = None
        if m:
            K = _object(data, "control", "").get("K")
            if not (isinstance(K, list) and len(K) == m and all(isinstance(r, list) and len(r) == n for r in K)):
                raise NotACertificate(f"control.K is not a list of {m} rows of {n} numbers")
            K = np.array([[_number(v, f"control.K[{i}][{j}]") for j, v in enumerate(r)] for i, r in enumerate(K)])
        elif data.get("control") is not None:
            raise NotACertificate("control is recorded, and the statement has no inputs")
        return cls(P, _number(data.get("c1"), "c1"), _number(data.get("c2_quadratic"), "c2_quadratic"),
                   _number(q.get("eps"), "quadratic.eps"), _vector(q.get("B_radius"), n, "quadratic.B_radius"),
                   theta, verified, form,
                   _number(data.get("c2"), "c2", optional=not verified), _number(data.get("w1"), "w1", optional=True),
                   _number(data.get("w2"), "w2", optional=not verified),
                   _number(data.get("eps"), "eps", optional=not verified), ly, g, K)


# ---- the certificate ------------------------------------------------------------------------

@dataclass(frozen=True)
class Certificate:
    """A certificate read back: its JSON (`data`), its statement, its typed claim, and its
    files, checked."""

    path: Path | None
    data: dict
    statement: Statement
    claim: Claim
    model: Path | None  # None: a certificate without a network (no neural core)
    leaves: Path | None

    @property
    def lyapunov(self) -> Lyapunov | None:
        """The Lyapunov core it claims, or None."""
        return self.claim.lyapunov

    def arrays(self) -> dict:
        """The leaf boxes and cells of CERT.leaves.npz (no pickles), by name."""
        return {} if self.leaves is None else load_npz(self.leaves, "leaves file")


def read_certificate(cert, given: Statement | None = None, model=None) -> Certificate:
    """The certificate `cert` (a path, or the dict `certify` returned) with its statement,
    checked (module docstring). `given`: a statement the reviewer ties it to (`safedoa check
    --system`): it must state what the certificate's statement does, and it stands in for
    the statement of a certificate written before certificates carried one. `model`: the
    model file, where the reviewer passes it (it may then lie anywhere)."""
    path = None if isinstance(cert, dict) else Path(cert)
    data = cert if path is None else read_json(path)
    name = f"certificate {printable(path)}" if path is not None else "the certificate"
    missing = [k for k in sorted(schema.Certificate.__required_keys__) if k not in data]
    if missing:
        raise NotACertificate(f"{name} lacks {', '.join(missing)}: not a safedoa certificate")
    wrong = schema.problems(data)  # the schema's types, field by field (`safedoa.problem.schema`)
    if wrong:
        raise _refused(name, wrong[0])
    statement = _statement(data, name, given)
    if data["model_file"] is None and model is None and data.get("verified") is True:  # nothing neural to claim
        raise CertificateError(f"{name} claims verified neural levels and names no model file")
    try:
        claim = Claim.of(data, statement.n, len(statement.inputs))
    except NotACertificate as exc:
        raise _refused(name, str(exc)) from None
    folder = path.parent if path is not None else None
    if data["model_file"] is None and model is None:  # no network
        model_path = None
    else:
        model_path = _resolve(folder, data["model_file"], model, "model file", "--model")
    leaves = None
    if data.get("leaves_file") is not None:
        leaves = _resolve(folder, data["leaves_file"], None, "leaves file", None)
    for file, key in ((model_path, "model_sha256"), (leaves, "leaves_sha256")):
        if file is None or (key not in data and path is None):  # a dict of certify's, in this process
            continue
        if key not in data:
            raise NotACertificate(f"{name} lacks {key} (the evidence of the obligation 'files')")
        if not isinstance(data[key], str):
            raise NotACertificate(f"{name}: {key} is not a string")
        if sha256(file) != data[key]:
            raise CertificateError(f"{printable(file)} does not match the certificate's hash")
    if model_path is not None:
        npz_arrays(model_path, "model file")
    if leaves is not None:
        _check_evidence(data, leaves, statement.n, len(statement.disturbances))
    if claim.lyapunov and statement.lyapunov is None:
        raise CertificateError(f"{name} claims a Lyapunov core, and its statement has no Lyapunov candidate L")
    return Certificate(path, data, statement, claim, model_path, leaves)


def _refused(name: str, problem: str) -> NotACertificate:
    """A certificate refused for `problem` ("FIELD is ..."), saying which obligation the field
    is the evidence of."""
    field = problem.split(" ", 1)[0].split("[", 1)[0]
    key = next((k for f, k in EVIDENCE_OF if field == f or field.startswith(f + ".")), None)
    return NotACertificate(f"{name}: {printable(problem)}" + (f" (the evidence of the obligation {key!r})" if key else ""))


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
        raise NotACertificate(f"{name}: its statement is refused: {printable(exc)}") from None
    if data.get("statement_sha256") != statement.digest:
        raise CertificateError(f"{name}: the statement does not match its digest statement_sha256 "
                               "(changed after certify wrote it)")
    if given is not None:
        why = statement.mismatch(given)
        if why:
            raise CertificateError(f"{name} does not state the given system: {printable(why)}")
    return statement


def _resolve(folder: Path | None, recorded, passed, what: str, option: str | None) -> Path:
    """The file a certificate names: `passed` where the caller passes it, else `recorded`
    relative to the certificate's folder, refused where it leads outside it."""
    if passed is not None:
        return Path(passed)
    if not isinstance(recorded, str) or not recorded or len(recorded) > 4096 or "\0" in recorded:
        raise NotACertificate(f"the certificate's {what} is not a file name")
    if folder is None:  # a dict from certify in this process: its paths are the caller's own
        return Path(recorded)
    file = (folder / recorded).resolve()
    if not file.is_relative_to(folder.resolve()):
        raise CertificateError(f"the {what} {printable(recorded)} lies outside the certificate's folder "
                               f"{printable(folder)}" + (f": pass it with {option} PATH to accept it" if option else ""))
    if not file.exists():
        raise CertificateError(f"{printable(file)} is missing")
    return file


def _check_evidence(data: dict, leaves: Path, n: int, p: int = 0) -> None:
    """The arrays of the leaves file (their headers only) against the limits and against what
    the certificate claims they hold, before any of them is loaded. With p disturbances the
    leaves are boxes of X x Theta (n + p columns)."""
    arrays = npz_arrays(leaves, "leaves file")
    claims = data.get("evidence") or {}
    if not isinstance(claims, dict):
        raise NotACertificate("the certificate's evidence is not an object")
    claimed = claims.get("leaves", {})
    if not isinstance(claimed, dict) or any(type(v) is not int or not 0 <= v <= MAX_LEAVES for v in claimed.values()):
        raise NotACertificate(f"the certificate claims leaf counts beyond the limit {MAX_LEAVES} a condition")
    cells, splits = claims.get("cells", 0), claims.get("splits", 0)
    if type(cells) is not int or not 0 <= cells <= MAX_CELLS:
        raise NotACertificate(f"the certificate claims {printable(_short(cells))} cells, beyond the limit {MAX_CELLS}")
    if type(splits) is not int or not 0 <= splits <= MAX_SPLITS:
        raise NotACertificate(f"the certificate claims {printable(_short(splits))} splits, beyond the limit {MAX_SPLITS}")
    for key, (shape, _) in arrays.items():
        part, _, field = key.rpartition("_")
        rows = shape[0] if shape else 0
        limit = MAX_CELLS if part == "cells" else MAX_LEAVES
        cols = n + p  # every condition's leaves are boxes of X x Theta
        if rows > limit or (field in ("lo", "hi") and (len(shape) != 2 or shape[1] != cols)) \
                or (field != "lo" and field != "hi" and len(shape) != 1):
            raise NotACertificate(f"the leaves file's {printable(key)} has shape {shape}, beyond the limits "
                                  f"({limit} rows, {cols} columns for boxes, one for the rest)")
        expect = cells if part == "cells" else claimed.get(part)
        if claims and expect is not None and rows != expect:
            raise CertificateError(f"the leaves file's {printable(key)} holds {rows} rows, the certificate claims {expect}")
