"""Papermill sweeps on Dask: the cartesian product of notebook parameters, one run per worker
task, gathered into one table.

Each run executes the notebook with papermill into its own folder under `out`
(`RUN/NOTEBOOK.ipynb`; the notebook's `artifacts` parameter points there, so its certificate
JSON and model land beside it) and ends by writing `RUN/result.json` (parameters, status,
error, the certificate's numbers). Every file is staged and renamed, so an interrupted run
leaves no half-written result. A run is done when its `result.json` says "ok" for the same
parameters and the same code version (`key`): a rerun skips it, and retries a failed one.

The runs go to a Dask cluster: a `distributed.LocalCluster` of `workers` processes with one
thread each by default (its torch threads: the cores shared out among the workers, so that
workers times threads does not exceed the cores), or the cluster at `scheduler`.
"""
from __future__ import annotations

import ast
import hashlib
import itertools
import json
import os
import time
import traceback
from pathlib import Path

from ..base.fileio import atomic_write, code_version

RESULT = "result.json"


def split_values(text: str) -> list:
    """'1,2,[30,30],none' -> [1, 2, [30, 30], None]: top-level commas split, each value a
    Python literal where it parses (none/null/true/false too), else a string."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch in "[(" and 1 or (-1 if ch in "])" else 0)
        cur += ch
    parts.append(cur)
    words = {"none": None, "null": None, "true": True, "false": False}
    out = []
    for p in (p.strip() for p in parts):
        if p.lower() in words:
            out.append(words[p.lower()])
            continue
        try:
            out.append(ast.literal_eval(p))
        except (ValueError, SyntaxError):
            out.append(p)
    return out


def parameters_of(notebook) -> dict:
    """The parameters a notebook (MyST .md or .ipynb) declares, with their defaults' text."""
    import tempfile

    import jupytext
    import papermill as pm

    with tempfile.TemporaryDirectory() as tmp:
        staged = Path(tmp) / "inspect.ipynb"
        jupytext.write(jupytext.read(notebook), staged, fmt="ipynb")
        return {k: v.get("default") for k, v in pm.inspect_notebook(str(staged)).items()}


def plan(notebook, grid: dict, profile: str = "quick", declared: dict | None = None) -> list[dict]:
    """Every combination of `grid` ({name: [values]}), after refusing a name the notebook
    does not declare (before anything runs); `declared`: its parameters, if already read."""
    declared = parameters_of(notebook) if declared is None else declared
    unknown = sorted(set(grid) - set(declared))
    if unknown:
        raise ValueError(f"{Path(notebook).name} has no parameter {', '.join(unknown)} "
                         f"(its parameters: {', '.join(declared)})")
    for name, values in grid.items():
        if not values:
            raise ValueError(f"parameter {name} has no values")
    names = list(grid)
    return [dict(zip(names, combo)) for combo in itertools.product(*(grid[n] for n in names))]


def run_name(params: dict) -> str:
    """A folder name for one run: its parameters, readable, with a short hash for safety."""
    text = "_".join(f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in params.items()) or "defaults"
    safe = "".join(c if c.isalnum() or c in "=_.-" else "-" for c in text)[:80]
    return f"{safe}-{hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:8]}"


def key(notebook, params: dict, profile: str, version: str) -> str:
    return hashlib.sha256(json.dumps([Path(notebook).name, params, profile, version], sort_keys=True)
                          .encode()).hexdigest()[:16]


def _numbers(folder: Path, profile: str) -> dict:
    """The certificate's numbers from a run's folder (empty if the notebook wrote none)."""
    from .report import certificates

    found = certificates(folder, profile)
    if not found:
        return {}
    c, p = found[0]
    a, t = c.get("areas", {}), c.get("times", {})
    out = {"system": c.get("system"), "c2": c.get("c2"), "w1": p["w1"] if p and p.get("verified") else c.get("w1"),
           "w2": c.get("w2") if c.get("verified") else None, "verified": c.get("verified"),
           "true_doa": a.get("true_doa"), "quadratic_coverage": a.get("quadratic_coverage"),
           "neural_coverage": a.get("neural_coverage"), "certified_coverage": a.get("certified_coverage"),
           "levels_s": t.get("levels_s"), "verify_s": t.get("final_verify_s"), "growth_s": t.get("growth_s")}
    if p:
        out["paper_neural_coverage"] = p.get("areas", {}).get("neural_coverage") if p.get("verified") else None
    return out


def execute(notebook: str, params: dict, profile: str, folder: str, run_key: str, threads: int = 1,
            artifacts: bool = True) -> dict:
    """One run (on a worker): papermill into `folder` (and, with `artifacts`, the notebook's
    `artifacts` parameter pointing there), then `result.json`. Never raises for a failing
    notebook: the error is the result."""
    import jupytext
    import papermill as pm

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    os.environ["OMP_NUM_THREADS"] = os.environ["SAFEDOA_THREADS"] = str(threads)  # the kernel inherits them
    src = Path(notebook)
    staged = folder / f".{src.stem}.tmp.ipynb"
    jupytext.write(jupytext.read(src), staged, fmt="ipynb")
    t0 = time.perf_counter()
    result = {"key": run_key, "params": params, "profile": profile, "status": "ok", "error": None}
    try:
        where = {"artifacts": str(folder.resolve())} if artifacts else {}
        pm.execute_notebook(str(staged), str(staged), parameters={"profile": profile, **where, **params},
                            cwd=str(src.resolve().parent), progress_bar=False, kernel_name="python3")
        staged.replace(folder / f"{src.stem}.ipynb")
        result |= _numbers(folder, profile)
    except Exception as exc:  # a failing run is recorded, the others go on
        staged.replace(folder / f"{src.stem}.failed.ipynb") if staged.exists() else None
        lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
        result |= {"status": "failed", "error": (lines[-1] if lines else type(exc).__name__)[:500],
                   "traceback": traceback.format_exc()[-4000:]}
    result["run_s"] = time.perf_counter() - t0
    atomic_write(folder / RESULT, lambda fh: fh.write(json.dumps(result, indent=1, default=str).encode()))
    return result


def done(folder: Path, run_key: str) -> dict | None:
    """The recorded result of a finished run with this key, or None."""
    try:
        r = json.loads((folder / RESULT).read_text())
    except (OSError, ValueError):
        return None
    return r if r.get("key") == run_key and r.get("status") == "ok" else None


def table(results: list[dict], names: list[str]):
    """The runs as a DataFrame: the parameters, then the numbers, the times, status, error."""
    import pandas as pd

    cols = ["system", "c2", "w1", "w2", "true_doa", "quadratic_coverage", "neural_coverage",
            "paper_neural_coverage", "certified_coverage", "levels_s", "verify_s", "growth_s", "run_s",
            "status", "error"]
    cols = [c for c in cols if c not in names]
    rows = [{**{n: json.dumps(r["params"][n]) if isinstance(r["params"][n], (list, dict)) else r["params"][n]
                for n in names}, **{c: r.get(c) for c in cols}} for r in results]
    return pd.DataFrame(rows, columns=[*names, *cols])


def figure(df, names: list[str]):
    """Certified coverage (and the neural ROA's) against the first parameter, one line per
    combination of the others."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ok = df[df.status == "ok"]
    x, rest = names[0], names[1:]
    groups = ok.groupby(rest, dropna=False) if rest else [((), ok)]
    for label, g in groups:
        g = g.sort_values(x)
        tag = ", ".join(f"{n}={v}" for n, v in zip(rest, label if isinstance(label, tuple) else (label,)))
        xs = g[x].astype(str)
        ax.plot(xs, 100 * g.certified_coverage.astype(float), "o-", label=f"certified {tag}".strip())
        if g.neural_coverage.notna().any():
            ax.plot(xs, 100 * g.neural_coverage.astype(float), "s--", label=f"neural ROA {tag}".strip())
    ax.set_xlabel(x)
    ax.set_ylabel("share of the true safe DOA [%]")
    ax.set_title(f"sweep: {len(ok)} of {len(df)} runs ok")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _write_outputs(out: Path, results: list[dict], names: list[str]):
    df = table(results, names)
    atomic_write(out / "runs.csv", lambda fh: fh.write(df.to_csv(index=False).encode()))
    atomic_write(out / "runs.html", lambda fh: fh.write(df.to_html(index=False, na_rep="-").encode()))
    fig = figure(df, names)
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write(out / "runs.png", lambda fh: fh.write(buf.getvalue()))
    import matplotlib.pyplot as plt

    plt.close(fig)
    return df


def sweep(notebook, grid: dict, out, profile: str = "quick", workers: int | None = None,
          scheduler: str | None = None, progress: bool = True):
    """Run the sweep (see the module docstring); returns the table (pandas DataFrame), also
    written to OUT/runs.csv, OUT/runs.html, with the figure OUT/runs.png."""
    from distributed import as_completed
    from tqdm import tqdm

    notebook = Path(notebook).resolve()
    declared = parameters_of(notebook)  # read once: it converts and inspects the notebook
    combos = plan(notebook, grid, profile, declared)
    artifacts = "artifacts" in declared
    names = list(grid)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    version = code_version(notebooks=True)
    results, todo = {}, []
    for params in combos:
        folder = out / run_name(params)
        k = key(notebook, params, profile, version)
        prev = done(folder, k)
        if prev is not None:
            results[run_name(params)] = prev | {"skipped": True}
        else:
            todo.append((params, folder, k))
    t0 = time.perf_counter()
    bar = tqdm(total=len(combos), initial=len(results), desc="sweep", unit="run", disable=not progress)
    failed = 0
    if todo:
        from ..search.cluster import Cluster

        cluster = Cluster.start(workers, scheduler)
        client, threads = cluster.client, cluster.threads
        try:
            futures = [client.submit(execute, str(notebook), p, profile, str(f), k, threads, artifacts, pure=False)
                       for p, f, k in todo]
            for fut in as_completed(futures):
                r = fut.result()
                results[run_name(r["params"])] = r
                failed += r["status"] != "ok"
                bar.update(1)
                bar.set_postfix(done=len(results) - failed, running=len(combos) - len(results),
                                failed=failed, elapsed=f"{time.perf_counter() - t0:.0f}s")
                _write_outputs(out, [results[run_name(p)] for p in combos if run_name(p) in results], names)
        finally:
            cluster.close()
    bar.close()
    return _write_outputs(out, [results[run_name(p)] for p in combos], names)
