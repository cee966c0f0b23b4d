"""Results as tables: pandas DataFrames, which the book renders as HTML tables.

`results` puts certificates side by side with the paper's published values (levels, areas,
coverage: numbers that depend on counts only, so the book compares them); `times` gives where
their time went (which depends on the machine, so the book does not compare it); `checks` the
final verification per condition and the independent check; `glance` gathers the
certificates a build wrote into one row per system.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

PAPER = "paper (published)"


def _pct(v):
    return None if v is None else round(100 * float(v), 1)


def _r(v, digits=4):
    return None if v is None else round(float(v), digits)


def _matrix(P):
    return "[" + ", ".join("[" + ", ".join(f"{v:.4g}" for v in row) + "]" for row in np.asarray(P)) + "]"


def results(certs: dict, published: dict | None = None) -> pd.DataFrame:
    """One column per certificate ({label: cert}) and one for `published` (the paper's
    values, `safedoa.reports.paper.PUBLISHED[system]`), one row per quantity."""
    cols = {}
    for label, cert in certs.items():
        a, ok = cert["areas"], cert["verified"]
        cols[label] = {
            "P": _matrix(cert["P"]) if len(cert["P"]) <= 2 else f"{len(cert['P'])} x {len(cert['P'])}",
            "c1": _r(cert["c1"]), "c2, quadratic": _r(cert["c2_quadratic"]),
            "c2, neural certificate": _r(cert["c2"]) if ok else None,
            "w1": _r(cert["w1"]) if ok and cert["w1"] is not None else None, "w2": _r(cert["w2"]) if ok else None,
            "true safe DOA [area]": _r(a["true_doa"]),
            "quadratic ROA [% of safe DOA]": _pct(a["quadratic_coverage"]),
            "neural ROA [% of safe DOA]": _pct(a["neural_coverage"]) if ok else None,
            "Lyapunov level l": _r(cert["lyapunov"]["level"]) if cert.get("lyapunov") else None,
            "{L <= l} [% of safe DOA]": _pct(a["lyapunov_coverage"]) if "lyapunov_coverage" in a else None,
            "certified region [% of safe DOA]": _pct(a["certified_coverage"]),
            "grown cells": cert["growth"]["grown_cells"] if "growth" in cert else None,
        }
    if published is not None:
        cols[PAPER] = {"P": _matrix(published["P"]) if "P" in published else None,
                       "c1": published.get("c1"), "c2, quadratic": published.get("c2")}
    table = pd.DataFrame(cols)
    table.index.name = "quantity"
    return table.astype(object).where(table.notna(), "-")


def times(certs: dict, training: dict | None = None) -> pd.DataFrame:
    """Seconds per stage of each certificate ({label: cert}), plus training seconds
    ({label: s}) where given."""
    cols = {label: {k.removesuffix("_s").replace("_", " ") + " [s]": round(v, 2) for k, v in c["times"].items()}
            for label, c in certs.items()}
    for label, s in (training or {}).items():
        cols.setdefault(label, {})["training [s]"] = round(s, 1)
    table = pd.DataFrame(cols)
    table.index.name = "stage"
    return table.astype(object).where(table.notna(), "-")


def checks(paths: dict, keep: bool = False) -> pd.DataFrame:
    """Per certificate file ({label: CERT.json}) and condition: its verification's status
    (the shell form's: the leaves of its level search), leaves and smallest margin, and whether `safedoa check` (`check.check_certificate`,
    an independent re-validation from the recorded leaves and cells) accepts it; (q) of the
    quadratic core and (L) of a Lyapunov core, which certify verifies apart, as check re-proved
    them. `keep`: each check's answer is kept beside its certificate (`check.kept_check`)."""
    from ..check import check_certificate, kept_check

    rows = {}
    for label, path in paths.items():
        cert = json.loads(Path(path).read_text())
        checked = kept_check(path) if keep else check_certificate(path)
        verdict = "valid" if checked["valid"] else "INVALID"
        for k, r in checked["conditions"].items():  # (q) of the quadratic core, (L) of a Lyapunov core
            if k not in cert["conditions"]:
                rows[f"{label}: ({k})"] = {"status": "re-proved" if r["ok"] else "failed", "leaves": r["leaves"],
                                           "smallest margin": "-", "safedoa check": verdict}
        for k, r in cert["conditions"].items():
            margin = "-" if r["min_margin"] is None else f"{r['min_margin']:.2e}"  # None: no box needed it
            rows[f"{label}: ({k})"] = {"status": r["status"], "leaves": r["leaves"],
                                       "smallest margin": margin, "safedoa check": verdict}
        if "cells" in checked:
            rows[f"{label}: grown cells"] = {"status": "re-proved" if checked["cells"]["ok"] else "failed",
                                             "leaves": checked["cells"]["cells"], "smallest margin": "-",
                                             "safedoa check": verdict}
    table = pd.DataFrame(rows).T
    table.index.name = "condition"
    return table


def cached_verification_times(cache, system, mlp, cert: dict, machine: str, **options) -> dict:
    """`verification_times` with the machine it was measured on, kept in `cache`
    (`safedoa.Cache`) and read back while the network, the certificate, the tools and the
    code are the same; the exported conditions go beside it."""
    tools = options.get("tools") or {}
    key = {"certificate": cert["request"], "model_sha256": cert["model_sha256"],
           "options": options | {"tools": {t: ok for t, (ok, _) in tools.items()}}}
    export_to = cache.folder / f"export-{system.name}-{cache.profile}"
    return cache.json(f"table-i-{system.name}-{cache.profile}.row", key,
                      lambda: verification_times(system, mlp, cert, export_to=export_to, **options)
                      | {"machine": machine})


def verification_times(system, mlp, cert: dict, bisection: bool = True, export_to=None,
                       tools: dict | None = None, dreal_delta: float = 1e-4, tool_time_s: float = 600.0) -> dict:
    """One row of Table I for `system`, its network and its paper-form certificate `cert`
    (`certify(..., form="paper")`, as the example chapters write it): the seconds that
    certificate recorded for the quadratic c2, the neural levels by our direct search and
    checking (a), (b), (c) at them; with `bisection`, the seconds of finding the levels by
    the paper's bisection with restarts; and the seconds of checking (a)-(c) at the levels by
    each installed tool of `tools` ({name: (installed, why)}: dReal's Python binding, and
    the command lines of `external.TOOLS`, run on the files exported to `export_to`)."""
    from ..certificates.certificate import conditions, find_levels, functions
    from ..exports import dreal_backend, external
    from ..exports.export import export

    tools = tools or {}
    P = np.asarray(cert["P"])
    row = {"quadratic c2 [s]": cert["quadratic"]["time_s"], "levels, direct [s]": cert["times"]["levels_s"],
           "w2, direct": cert["w2"] if cert["verified"] else None}
    if bisection:
        bis = find_levels(system, mlp, P, cert["c2_quadratic"], cert["c1"], eps=cert["eps"], method="bisection")
        row |= {"levels, bisection [s]": bis.time_s, "w2, bisection": bis.w2}
    if not cert["verified"]:
        return row
    row["check a-c, ours [s]"] = cert["times"]["final_verify_s"]
    conds = conditions(system, functions(system, mlp, P, crown=False), cert["c2"], cert["w1"], cert["w2"])
    if tools.get("dReal (Python)", (False,))[0]:
        dr = {k: dreal_backend.verify_dreal(c, dreal_delta, tool_time_s) for k, c in conds.items()}
        row["check a-c, dReal [s]"] = sum(r.stats.total_s for r in dr.values())
        row["dReal says"] = ", ".join(f"{k} {r.status}" for k, r in dr.items())
    if export_to is None:
        return row
    folder = export(conds, export_to)[0].parent
    for tool in external.TOOLS:
        if tools.get(tool, (False,))[0]:
            name = (lambda k: f"abcrown_{k}.yaml") if tool == "alpha-beta-CROWN" else (lambda k: f"{k}.smt2")
            runs = {k: external.run(tool, folder / name(k), tool_time_s, dreal_delta) for k in conds}
            row[f"check a-c, {tool} CLI [s]"] = sum(r["seconds"] for r in runs.values())
            row[f"{tool} CLI says"] = ", ".join(f"{k} {r['status']}" for k, r in runs.items())
    return row


def _training_s(cert: dict, folder: Path):
    from ..enclosures.network import load_model

    path = Path(cert.get("model_file") or "")
    if not path.is_file():
        path = folder / path.name
    try:
        return load_model(path).metadata.get("wall_time_s")
    except Exception:  # a model file gone or unreadable: the table says "-"
        return None


def certificates(folder, profile: str = "quick") -> list[tuple[dict, dict | None]]:
    """The certificates the example chapters wrote under `folder`: (ours, the paper form's or
    None) for each SYSTEM-PROFILE.json beside its SYSTEM-PROFILE-paper.json."""
    from ..problem.schema import FORMAT

    folder = Path(folder)
    out = []
    for path in sorted(folder.glob(f"*-{profile}.json")):
        if path.stem.endswith(f"-{profile}-paper"):  # profile "paper": X-paper-paper.json is the paper form's
            continue
        cert = json.loads(path.read_text())
        if cert.get("format") != FORMAT:  # another file of the folder (a kept table row)
            continue
        paper = path.with_name(f"{path.stem}-paper.json")
        out.append((cert, json.loads(paper.read_text()) if paper.is_file() else None))
    return out


def glance(folder, profile: str = "quick") -> tuple[pd.DataFrame, pd.DataFrame]:
    """From the certificates a build wrote under `folder` (SYSTEM-PROFILE.json, ours, and
    SYSTEM-PROFILE-paper.json, the paper's form): (results, times), one row per system, the
    paper's published c2 and Table I beside ours."""
    from .paper import PUBLISHED, TABLE_I

    folder = Path(folder)
    rows, trows = {}, {}
    for c, p in certificates(folder, profile):
        name = c["system"]
        a = c["areas"]
        rows[name] = {
            "quadratic ROA [%]": _pct(a["quadratic_coverage"]),
            "neural ROA, paper form [%]": _pct(p["areas"]["neural_coverage"]) if p and p["verified"] else None,
            "neural ROA, shell form [%]": _pct(a["neural_coverage"]) if c["verified"] else None,
            "certified, grown [%]": _pct(a["certified_coverage"]),
            "c2": _r(c["c2_quadratic"]), "paper: c2": PUBLISHED.get(name, {}).get("c2"),
            "w1, paper form": _r(p["w1"]) if p and p["verified"] else None,
            "w2, paper form": _r(p["w2"]) if p and p["verified"] else None,
            "w2, shell form": _r(c["w2"]) if c["verified"] else None,
        }
        t = c["times"]
        train_s = _training_s(c, folder)
        trows[name] = {"training [s]": None if train_s is None else round(train_s, 1),
                       "levels + verification, shell [s]": round(t.get("levels_s", 0) + t.get("final_verify_s", 0), 2),
                       "levels + verification, paper form [s]": round(p["times"].get("levels_s", 0)
                                                                      + p["times"].get("final_verify_s", 0), 2) if p else None,
                       "growth [s]": round(t["growth_s"], 2) if "growth_s" in t else None}
        for tool, s in TABLE_I.get(name, {}).items():
            trows[name][f"paper: {tool} [s]"] = s
    out = []
    for r in (rows, trows):
        df = pd.DataFrame(r).T
        df.index.name = "system"
        out.append(df.astype(object).where(df.notna(), "-"))
    return tuple(out)


def downloads(paths, folder="../downloads"):
    """Copy `paths` (a certificate JSON, a figure) into `folder`, which the book's HTML build
    copies beside its pages (`html_extra_path`), and return links to them for a notebook."""
    import shutil

    from IPython.display import HTML

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    links = []
    for p in map(Path, paths):
        shutil.copyfile(p, folder / p.name)
        links.append(f'<a href="../{p.name}" download>{p.name}</a>')
    return HTML("Download: " + " &middot; ".join(links))


# ---- the paper authors' networks (chapter 13) ---------------------------------------------

def _authors(reference, name: str):
    """The system on the box of the authors' specification, its levels, their network, its P
    and its file."""
    import dataclasses

    from ..enclosures.network import load_model
    from ..problem.systems import load_system
    from .paper import AUTHOR_SPECS

    spec, path = AUTHOR_SPECS[name], Path(reference) / f"{name}.npz"
    system = dataclasses.replace(load_system(name), domain=spec["box"])
    return system, spec, load_model(path, system.n), np.load(path)["P"], path


def authors_networks_missing(reference, names) -> list:
    """Which of the authors' networks `names` are not in the folder `reference`."""
    return [n for n in names if not (Path(reference) / f"{n}.npz").is_file()]


def _kept_for_authors(cache, what: str, name: str, path: Path, eps: float, max_boxes: int, compute) -> dict:
    import hashlib

    from .paper import AUTHOR_SPECS

    key = {"network": hashlib.sha256(path.read_bytes()).hexdigest(), "spec": AUTHOR_SPECS[name], "eps": eps,
           "max_boxes": max_boxes}
    return cache.json(f"authors-{what}-{name}", key, compute)


def authors_audit(cache, reference, name: str, eps: float = 0.0, max_boxes: int = 2_000_000) -> dict:
    """Conditions (a), (b), (c) of the Proposition for the authors' network at the levels of
    their specification (a = w1 in (a), b the start of the shell of (c)), each
    `verify.Result.summary()`; kept in `cache` by the network file, the specification, eps,
    the budget and the code."""
    from ..certificates.certificate import check_levels
    from ..search.verify import Budget

    system, spec, mlp, P, path = _authors(reference, name)
    return _kept_for_authors(cache, "audit", name, path, eps, max_boxes, lambda: {
        k: r.summary() for k, r in check_levels(system, mlp, P, spec["c2"], spec["a"], spec["w2"], eps=eps,
                                                 shell_from=spec["b"], budget=Budget(boxes=max_boxes)).items()})


def authors_levels(cache, reference, name: str, eps: float = 0.0, max_boxes: int = 2_000_000) -> dict:
    """The largest levels our verifier certifies for the authors' network, in the box of
    their specification, with their P and c2 (`certificate.find_levels`); kept in `cache`."""
    from ..certificates.certificate import find_levels
    from ..search.verify import Budget

    system, spec, mlp, P, path = _authors(reference, name)
    return _kept_for_authors(cache, "levels", name, path, eps, max_boxes, lambda: find_levels(
        system, mlp, P, spec["c2"], eps=eps, budget=Budget(boxes=max_boxes)).summary())


def shares_figure(results: pd.DataFrame):
    """Bars, per system, of the share of its true safe DOA that each certified region covers
    (the columns of `glance`'s results that end in [%]; "-": not certified, no bar)."""
    import matplotlib.pyplot as plt

    cols = [c for c in results.columns if c.endswith("[%]")]
    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    width = 0.8 / len(cols)
    for k, c in enumerate(cols):
        v = [float(x) if x != "-" else 0.0 for x in results[c]]
        bars = ax.bar(np.arange(len(results)) + (k - (len(cols) - 1) / 2) * width, v, width, label=c[:-4])
        ax.bar_label(bars, labels=[f"{x:.0f}" if x != "-" else "" for x in results[c]], fontsize=7)
    ax.set_xticks(np.arange(len(results)), results.index)
    ax.set_ylabel("share of the true safe DOA [%]")
    ax.set_ylim(0, 110)
    ax.legend(fontsize=8, loc="upper left", ncol=2)
    return fig
