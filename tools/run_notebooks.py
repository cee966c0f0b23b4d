"""Execute the book's notebooks with papermill: notebooks/*.md -> book/notebooks/*.ipynb.

Each MyST source is converted with jupytext and executed with the parameters of a profile
(`quick` for CI, `paper` for the paper's settings) plus any `-p name value` overrides.
An output is written to a temporary file and renamed only when the notebook ran to the
end, so an interrupted or failed run never leaves a half-written notebook in the book; a
failed run is kept in book/failed/NAME.ipynb for inspection (outside the pages and tests).

The chapters run `--jobs` at a time (default: one per core) on a local Dask cluster, a
chapter after those it reads from (`AFTER`: the network chapter 4 trains, the certificates
chapters 6 and 7 write), so that nothing is computed twice, and the chapters others wait for
first; any chapter still computes what
it needs when run alone (`--only`). Every kernel runs torch on one thread (OMP_NUM_THREADS=1,
as nbval's kernels do, tests/conftest.py), so that what the book prints does not depend on
the machine's number of cores, and on the CPU kernels `import safedoa` pins
(`safedoa.base.kernels`; the kernels inherit the environment), so that it does not depend on the
machine's CPU.

    python tools/run_notebooks.py --profile quick [--only 02-value-functions] [-p grid 101] [--jobs 2]
"""
from __future__ import annotations

import argparse
import ast
import os
import sys
import time
from pathlib import Path

import jupytext
import papermill as pm
from tqdm import tqdm

import safedoa  # noqa: F401  # pins the CPU kernels in the environment the kernels inherit

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "notebooks"
OUT = ROOT / "book" / "notebooks"
FAILED = ROOT / "book" / "failed"
# what each chapter reads that another chapter makes (book/artifacts): it runs after them
AFTER = {"05-verified-roas": ["04-neural-solution"], "06-van-der-pol": ["04-neural-solution"],
         "12-verification-times": ["06-van-der-pol", "07-two-machine"],
         "09-grown-region": ["06-van-der-pol", "08-power-4d"],
         "14-results": ["06-van-der-pol", "07-two-machine", "08-power-4d", "09-grown-region"],
         "16-guide-certificates": ["06-van-der-pol"]}


# the chapters that take a minute or more in the quick profile (their seconds are printed at the end)
LONG = {"06-van-der-pol", "07-two-machine", "08-power-4d", "13-authors-networks", "10-robust-doa",
        "11-controlled-case"}
KERNEL_THREADS = "1"


def execute(src: Path, profile: str, overrides: dict, out: Path) -> float:
    """Run one notebook into out/NAME.ipynb (staged, renamed when it ran to the end), its
    kernel on `KERNEL_THREADS` torch threads; its seconds."""
    os.environ["OMP_NUM_THREADS"] = KERNEL_THREADS  # the kernel inherits it
    staged, target = out / f".{src.stem}.tmp.ipynb", out / f"{src.stem}.ipynb"
    nb = jupytext.read(src)
    jupytext.write(nb, staged, fmt="ipynb")
    # a page without a parameters cell (the methods appendix: text only) is run as it is
    takes = any("parameters" in c.metadata.get("tags", []) for c in nb.cells)
    start = time.perf_counter()
    try:
        pm.execute_notebook(str(staged), str(staged), parameters={"profile": profile, **overrides} if takes else {},
                            cwd=str(out), progress_bar=False, kernel_name="python3")
    except BaseException:
        FAILED.mkdir(parents=True, exist_ok=True)
        staged.replace(FAILED / f"{src.stem}.ipynb")
        raise
    staged.replace(target)
    (FAILED / f"{src.stem}.ipynb").unlink(missing_ok=True)
    return time.perf_counter() - start


def run(names, profile: str, overrides: dict, out: Path = OUT, jobs: int = 1, after: dict = AFTER) -> dict:
    """Execute `names` (notebook sources), `jobs` at a time, each after those `after` names
    for it; {stem: seconds}."""
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".*.tmp.ipynb"):  # staged by a run that was killed (SIGKILL, SIGTERM)
        stale.unlink()
    names = list(names)
    if jobs <= 1 or len(names) <= 1:
        return {src.stem: execute(src, profile, overrides, out)
                for src in tqdm(names, desc=f"notebooks ({profile})", unit="nb")}
    from distributed import wait

    from safedoa.search.cluster import Cluster

    stems = {src.stem: src for src in names}
    # a chapter others wait for first, then the longest (`LONG`), so that the two runs end together
    first = sorted(stems, key=lambda c: (-len(_waiting_on(c, after)), c not in LONG, c))
    times, running = {}, {}
    bar = tqdm(total=len(names), desc=f"notebooks ({profile}, {jobs} at a time)", unit="nb")
    cluster = Cluster.start(workers=jobs)
    try:
        while len(times) < len(stems):
            ready = [c for c in first if c not in times and c not in running
                     and all(d in times or d not in stems for d in after.get(c, []))]
            for c in ready[:jobs - len(running)]:
                running[c] = cluster.client.submit(execute, stems[c], profile, overrides, out, key=f"notebook-{c}",
                                                   pure=False)
            finished = wait(list(running.values()), return_when="FIRST_COMPLETED").done
            for c in [c for c, fut in running.items() if fut in finished]:
                times[c] = running.pop(c).result()  # a failed chapter raises here; the others are stopped
                bar.update(1)
                bar.set_postfix_str(c)
    finally:
        bar.close()
        cluster.close()
    return {src.stem: times[src.stem] for src in names}


def _waiting_on(stem: str, after: dict) -> set:
    """The chapters that wait for `stem`, directly or not: the more, the sooner it starts."""
    direct = {c for c, deps in after.items() if stem in deps}
    return direct.union(*(_waiting_on(c, after) for c in direct))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=["quick", "paper"], default="quick")
    ap.add_argument("--only", action="append", default=[], help="notebook stem (repeatable)")
    ap.add_argument("--jobs", type=int, default=None,
                    help="notebooks run at a time (default: one per core)")
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                    help="parameter override, value parsed as a Python literal when possible")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    overrides = {}
    for name, value in args.p:
        try:
            overrides[name] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            overrides[name] = value
    names = sorted(SOURCES.glob("*.md"))
    if args.only:
        names = [n for n in names if n.stem in args.only]
        missing = set(args.only) - {n.stem for n in names}
        if missing:
            ap.error(f"no notebook named {', '.join(sorted(missing))} in notebooks/")
    for src in names:  # refuse a parameter a notebook does not declare, before running any
        staged = OUT / f".{src.stem}.inspect.ipynb"
        OUT.mkdir(parents=True, exist_ok=True)
        jupytext.write(jupytext.read(src), staged, fmt="ipynb")
        declared = pm.inspect_notebook(str(staged))
        staged.unlink()
        if not declared:  # a page that takes no parameters (the methods appendix) runs as it is
            continue
        unknown = sorted(set(overrides) | {"profile"} - set(declared))
        if unknown:
            ap.error(f"{src.name} has no parameter {', '.join(unknown)} "
                     f"(its parameters: {', '.join(declared)})")
    from safedoa.base.threads import cores

    jobs = len(cores()) if args.jobs is None else args.jobs
    if jobs < 1:
        ap.error(f"--jobs must be positive, got {jobs}")
    times = run(names, args.profile, overrides, jobs=jobs)
    for stem, t in times.items():
        print(f"{stem:32s} {t:7.1f} s")
    print(f"{'total':32s} {sum(times.values()):7.1f} s of kernels, {time.perf_counter() - t0:.1f} s wall "
          f"({jobs} at a time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
