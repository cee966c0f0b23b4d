"""Execute the book's notebooks with papermill: notebooks/*.md -> book/notebooks/*.ipynb.

Each MyST source is converted with jupytext and executed with the parameters of a profile
(`quick` for CI, `paper` for the paper's settings) plus any `-p name value` overrides.
An output is written to a temporary file and renamed only when the notebook ran to the
end, so an interrupted or failed run never leaves a half-written notebook in the book; a
failed run is kept in book/failed/NAME.ipynb for inspection (outside the pages and tests).

    python tools/run_notebooks.py --profile quick [--only 02-value-functions] [-p grid 101]
"""
from __future__ import annotations

import argparse
import ast
import sys
import time
from pathlib import Path

import jupytext
import papermill as pm
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "notebooks"
OUT = ROOT / "book" / "notebooks"
FAILED = ROOT / "book" / "failed"


def run(names, profile: str, overrides: dict, out: Path = OUT) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(".*.tmp.ipynb"):  # staged by a run that was killed (SIGKILL, SIGTERM)
        stale.unlink()
    times = {}
    for src in tqdm(names, desc=f"notebooks ({profile})", unit="nb"):
        nb = jupytext.read(src)
        staged = out / f".{src.stem}.tmp.ipynb"
        target = out / f"{src.stem}.ipynb"
        jupytext.write(nb, staged, fmt="ipynb")
        start = time.perf_counter()
        try:
            pm.execute_notebook(str(staged), str(staged), parameters={"profile": profile, **overrides},
                                cwd=str(out), progress_bar=False, kernel_name="python3")
        except BaseException:
            FAILED.mkdir(parents=True, exist_ok=True)
            staged.replace(FAILED / f"{src.stem}.ipynb")
            raise
        staged.replace(target)
        (FAILED / f"{src.stem}.ipynb").unlink(missing_ok=True)
        times[src.stem] = time.perf_counter() - start
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", choices=["quick", "paper"], default="quick")
    ap.add_argument("--only", action="append", default=[], help="notebook stem (repeatable)")
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"),
                    help="parameter override, value parsed as a Python literal when possible")
    args = ap.parse_args(argv)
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
        unknown = sorted(set(overrides) | {"profile"} - set(declared))
        if unknown:
            ap.error(f"{src.name} has no parameter {', '.join(unknown)} "
                     f"(its parameters: {', '.join(declared)})")
    times = run(names, args.profile, overrides)
    for stem, t in times.items():
        print(f"{stem:32s} {t:7.1f} s")
    print(f"{'total':32s} {sum(times.values()):7.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
