"""The verdict: a certificate re-validated (`safedoa check CERT.json`), obligation by
obligation (`obligations.OBLIGATIONS`).

The certificate is read within limits (`reader`); the relations between its numbers are
discharged (`obligations.relations`); then, by evidence, the equilibrium, the quadratic core
(`quadratic`), every condition's leaves (`leaves`) and the grown cells (`cells`). The answer
lists each obligation discharged, in order, or names the first that is not. The engine's
twin is `safedoa.certificates.pipeline` (certify).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import sympy as sp

from .cells import check_cells
from .functions import Checker
from .leaves import check_leaves, conditions, partition_error
from .obligations import relations
from .quadratic import SEARCH_BOXES, SEARCH_DEPTH, SEARCH_DIMENSIONS, quadratic_core
from .reader import Certificate, CertificateError, NotACertificate, read_certificate, sha256


def kept_check(cert_path) -> dict:
    """`check_certificate(cert_path)`, kept at CERT.check.json and read back while every file
    it reads (the certificate, its leaves, its model) and the library's code are the same, by
    their sha256 (`fileio.cached_json`): the book's chapters and their tests read the answer
    of one check."""
    from ..base.fileio import cached_json, code_version

    path = Path(cert_path)
    files = {str(path): sha256(path)}
    try:  # reading it checks the model's and the leaves' sha256 against those it records: key on them
        c = read_certificate(path)
        files |= {str(f): c.data.get(k) or sha256(f) for f, k in ((c.model, "model_sha256"), (c.leaves, "leaves_sha256"))
                  if f is not None and f.is_file()}
    except CertificateError:  # refused: the answer says why, keyed by the certificate alone
        pass
    key = {"files": files, "code": code_version()}
    return cached_json(path.with_name(path.stem + ".check.json"), key, lambda: check_certificate(path))


def check_certificate(cert, depth: int = 16, budget: int = 2048, given=None, model=None,
                      progress: bool = False, cluster=None) -> dict:
    """Re-validate the certificate `cert` (CERT.json, or a `reader.Certificate` already read)
    obligation by obligation (`obligations.OBLIGATIONS`): its statement (rebuilt from its
    data, its digest checked), the hashes of its model and leaf files, the relations between
    its numbers, the quadratic core, the partition of X by the leaves of each condition, each
    leaf, and each grown cell (`cells.check_cells`). Returns {"valid": bool, "statement": its
    lines, "statement_sha256": ..., "obligations": those discharged, in order [{"key", "by"}],
    "failed": the key of the one that is not, "reason": why, "conditions": {...}, "cells":
    {...}, "times": where the seconds went: reading, each condition, the cells, in all}; a
    certificate that reads but does not match what it says (a hash, the given statement) is
    INVALID, with the reason. `depth` and `budget`: bisections and sub-boxes allowed per leaf
    or cell. `given` (a `statement.Statement`) and `model`: what a reviewer ties the
    certificate to, or passes from outside its folder (`reader.read_certificate`). A file
    that is not a certificate, or is beyond the reader's limits, is an error
    (`reader.NotACertificate`), not a verdict. `progress`: a bar per condition and one for
    the cells (tqdm, on stderr). `cluster` (`safedoa.search.cluster.Cluster`): the leaves and cells
    are re-proved in parts on its workers, the same proofs and the same verdict."""
    start = time.perf_counter()
    path = cert.path if isinstance(cert, Certificate) else Path(cert)
    out = {"certificate": str(path), "conditions": {}, "valid": False, "times": {}}
    try:
        c = cert if isinstance(cert, Certificate) else read_certificate(path, given, model)
    except NotACertificate:
        raise
    except CertificateError as exc:
        return out | {"reason": str(exc)}
    out |= {"statement": c.statement.lines(76), "statement_sha256": c.statement.digest}  # printed indented by 4
    out["times"]["read_s"] = time.perf_counter() - start
    try:  # an enclosure that overflows is inf (NaN: unproved, `I`), which proves nothing: no warning
        with np.errstate(over="ignore", invalid="ignore"):
            return _check(c, out, depth, budget, progress, cluster)
    finally:
        out["times"]["total_s"] = time.perf_counter() - start


def _check(c, out: dict, depth: int, budget: int, progress: bool = False, cluster=None) -> dict:
    from ..enclosures.network import load_model

    claim, controlled = c.claim, c.statement
    st = controlled.closed_loop(claim.K) if controlled.inputs and claim.K is not None else controlled  # (q)'s system
    done = out["obligations"] = [{"key": "statement", "by": f"rebuilt from its data, sha256 {st.digest[:16]}..."},
                                 {"key": "files", "by": "sha256 of " + " and ".join(
                                     w for w, f in (("the model", c.model), ("the leaves", c.leaves)) if f) or "none"}]
    verified, growth, ly = claim.verified, claim.growth, claim.lyapunov

    def fails(key: str, why: str) -> dict:
        out["failed"] = key
        out["reason"] = f"obligation {key}: {why}"
        return out

    if not (verified or growth or ly):
        return fails("statement", "the certificate does not claim verified levels, a Lyapunov core or cells")
    if c.leaves is None:
        return fails("files", "the certificate names no leaves file: no evidence for (q)")
    for key, why, holds in relations(claim, controlled):
        if why is not None:
            return fails(key, why)
        done.append({"key": key, "by": holds})
    mlp = None if c.model is None else load_model(c.model, st.n)
    checker = Checker(st.states, st.f, st.g, claim.P, mlp.weights if mlp else [], mlp.biases if mlp else [],
                      lyapunov=st.lyapunov if ly else None, h=st.dt, theta=st.disturbances)
    if not _equilibrium(checker):
        return fails("equilibrium", "the origin is not an equilibrium of the statement's f"
                     + (" for every theta (f(0, theta) is not identically 0)" if st.disturbances else ""))
    done.append({"key": "equilibrium", "by": "f(0) = 0: " + ("own interval enclosure" if not st.disturbances
                                                           else "f(0, theta) identically 0 (sympy)")})
    T_lo, T_hi = checker.Theta
    top = (np.concatenate([st.lo, T_lo]), np.concatenate([st.hi, T_hi]))  # X x Theta (X without theta)
    data = c.arrays()
    for k, (premise, conclusion) in conditions(claim, len(st.g), st.box).items():
        began = time.perf_counter()
        if k == "q" and "q_lo" not in data:  # a certificate written before (q) had leaves: searched from X
            if st.n + len(T_lo) > SEARCH_DIMENSIONS:
                return fails("(q)", f"the leaves file holds no leaves of (q), and a search from X is made in at "
                             f"most {SEARCH_DIMENSIONS} dimensions")
            lo, hi, d, b = top[0][None], top[1][None], SEARCH_DEPTH, SEARCH_BOXES
        else:
            if f"{k}_lo" not in data or f"{k}_hi" not in data:
                return fails(_KEY.get(k, f"({k})"), f"the leaves file holds no leaves of ({k})")
            lo, hi, d, b = data[f"{k}_lo"], data[f"{k}_hi"], depth, budget
        err = partition_error(lo, hi, *top)
        with _bar(len(lo), f"check ({k}): leaves re-proved", "leaf", progress) as bar:
            bad = None if err else check_leaves(checker, premise, conclusion, lo, hi, d, b, bar.update, cluster)
        ok = err is None and bad is None
        out["conditions"][k] = {"ok": ok, "leaves": int(len(lo))} | ({"searched": True} if d == SEARCH_DEPTH else {})
        out["times"][f"{k}_s"] = time.perf_counter() - began
        if err:
            out["conditions"][k]["reason"] = err
        if bad is not None:
            out["conditions"][k]["reason"] = f"leaf {bad} {lo[bad].tolist()} .. {hi[bad].tolist()} is not re-proved"
        if not ok:
            return fails(_KEY.get(k, f"({k})"), out["conditions"][k]["reason"])
        if k == "q":  # E = {V_P <= c2} a safe ROA beside (q): its grids bounded in any dimension
            core = quadratic_core(checker, claim, st)
            if core is not None:
                out["conditions"][k] |= {"ok": False, "reason": f"obligation {core[0]}: {core[1]}"}
                return fails(*core)
            done += [{"key": "P", "by": "symmetric positive definite, by exact elimination in rationals"},
                     {"key": "closed form", "by": f"B in S, c1 = {claim.c1:.6g} <= a1 of Section X-A: own bounds on B"},
                     {"key": "E in X", "by": f"{{V_P <= {claim.c2_quadratic:.6g}}} in X: exact extents"}]
        done.append({"key": _KEY.get(k, f"({k})"), "by": ("" if k in ("q", "L") else f"({k}): ")
                     + f"{len(lo)} leaves partitioning X"
                     + (" x Theta" if st.disturbances else "") + ", re-proved"})
    if growth:
        began = time.perf_counter()
        with _bar(len(data.get("cells_index", ())), "check: grown cells re-proved", "cell", progress) as bar:
            if controlled.inputs:  # each cell under its control: f(., u_C) of the statement, its own checker
                maps = [Checker(controlled.states, [fi.xreplace({v: sp.Float(float(x)) for (v, _, _), x in zip(controlled.inputs, u)})
                                                    for fi in controlled.f], controlled.g, claim.P, [], [])
                        for u in growth.controls]
                out["cells"] = check_cells(maps, growth, data, claim.P, claim.c2_quadratic, depth=depth, budget=budget,
                                           tick=bar.update, cluster=cluster)
            else:
                out["cells"] = check_cells(checker, growth, data, claim.P, claim.c2_quadratic,
                                           claim.w2 if verified else None, ly.level if ly else None,
                                           depth=depth, budget=budget, tick=bar.update, cluster=cluster)
        out["times"]["cells_s"] = time.perf_counter() - began
        if not out["cells"]["ok"]:
            return fails(out["cells"].get("obligation", "cells re-proved"), out["cells"]["reason"])
        done += [{"key": "cells", "by": f"{out['cells']['cells']} cells inside the grid, none twice, none overlapping"},
                 {"key": "controlled cells re-proved" if controlled.inputs else "cells re-proved",
                  "by": f"{out['cells']['cells']} cells, round by round"
                  + (", each under its own control held for its steps" if controlled.inputs else "")}]
    out["valid"] = True
    out["claim"] = claim_text(c, out.get("cells", {}).get("cells", 0), list(out["conditions"]))
    return out


_KEY = {"a": "(a), (b), (c) or (s)", "b": "(a), (b), (c) or (s)", "c": "(a), (b), (c) or (s)",
        "s": "(a), (b), (c) or (s)", "q": "(q)", "L": "(L)"}


def _bar(total: int, desc: str, unit: str, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not progress, leave=False)


def _equilibrium(checker: Checker) -> bool:
    """Is the origin an equilibrium of f: f(0) enclosed around 0 by own interval bounds, or,
    with disturbances, f(0, theta) = 0 identically (sympy: c1's local argument needs it for
    every theta, which no sample shows)."""
    if checker.theta:
        return all(sp.simplify(fi.xreplace({x: 0 for x in checker.states})) == 0 for fi in checker.f)
    zero = np.zeros((1, len(checker.states)))
    return all(v.lo[0] <= 0 <= v.hi[0] for v in (checker.bounds(f"f{i}", zero, zero) for i in range(len(checker.f))))



def claim_text(c, cells: int, proved: list) -> str:
    """What a valid certificate `c` (a `reader.Certificate`) proves, in one sentence: its
    region R is a safe ROA."""
    claim = c.claim
    parts = [f"{{V_P <= {claim.c2_quadratic:.6g}}}"]
    if claim.verified:
        parts.append(f"{{x in X : W_N(x) <= {claim.w2:.6g}}}")
    if claim.lyapunov:
        parts.append(f"{{x in X : L(x) <= {claim.lyapunov.level:.6g}}}")
    if cells:
        parts.append(f"{cells} grown cells")
    if c.statement.inputs:
        g = c.claim.growth
        hold = ("u_C of its cell elsewhere" if g is None or g.steps == 1 else
                f"u_C of its cell held for the cell's j <= {g.steps} steps elsewhere, then chosen again")
        return (f"R = {' u '.join(parts)} is safely null-controllable with the feedback kappa = K x on "
                f"{parts[0]}, {hold} (controls in U): every closed-loop trajectory from R "
                f"stays in S and converges to 0 (re-proved here: {', '.join(f'({k})' for k in proved)}"
                f"{' and the cells' if cells else ''})")
    theta = bool(c.statement.disturbances)
    every = ("for every sequence theta_k in Theta, " if theta else "")
    return (f"R = {' u '.join(parts)} is a {'robust ' if theta else ''}safe ROA: {every}every trajectory from R "
            "stays in S and converges to 0 "
            f"(re-proved here: {', '.join(f'({k})' for k in proved)}"
            f"{' and the cells' if cells else ''})")
