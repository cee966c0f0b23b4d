"""`safedoa sweep`: papermill runs of a notebook over a grid of parameters, on Dask workers."""
from __future__ import annotations

import sys

from . import options as o


def add_sweep(p):
    p.add_argument("notebook", help="a notebook (notebooks/NAME.md or .ipynb)")
    p.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "V1,V2,..."),
                   help="a parameter and its values (repeatable; the runs are every combination)")
    o.PROFILE.add(p, help="the notebooks' profile (default quick)")
    o.OUT.add(p, help="folder of the runs and the table (reruns skip finished runs)")
    o.WORKERS.add(p, type=int, help="local Dask workers (default 2, at most the cores)")
    o.add(p, o.SCHEDULER)
    p.set_defaults(run=sweep)


def sweep(args) -> int:
    from ..reports.sweep import split_values, sweep

    grid = {}
    for name, values in args.p:
        if name in grid:
            raise ValueError(f"parameter {name} given twice")
        grid[name] = split_values(values)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be at least 1, got {args.workers}")
    df = sweep(args.notebook, grid, args.out, args.profile, args.workers, args.scheduler)
    ok = int((df.status == "ok").sum())
    print(f"{ok} of {len(df)} runs ok; table: {args.out}/runs.csv, {args.out}/runs.html; figure: {args.out}/runs.png")
    for _, r in df[df.status != "ok"].iterrows():
        print(f"failed: {', '.join(f'{n}={r[n]}' for n, _ in args.p)}: {r.error}", file=sys.stderr)
    return 0 if ok == len(df) else 1
