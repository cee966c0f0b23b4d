"""The commands that read a certificate: `member`, `check`, `plot` and `control`. `check`
never imports torch (tests/test_startup.py)."""
from __future__ import annotations

import textwrap

from . import options as o
from .common import emit, given, startup_s

CHECK_ALONE = 200_000  # leaves and cells a certificate's check re-proves in this process by default


def add_member(p):
    o.add(p, o.CERTIFICATE, o.POINTS, *o.READS_A_CERTIFICATE[1:], o.JSON)
    p.set_defaults(run=member)


def points(args):
    """The states of POINTS.npy, or an error naming the file."""
    import numpy as np

    try:
        return np.load(args.points)
    except (OSError, ValueError) as exc:
        raise ValueError(f"points file {args.points!r} could not be read ({exc})") from None


def member(args) -> int:
    import numpy as np

    from ..certificates.region import load_region

    region = load_region(args.certificate, model=args.model, given=given(args))
    x = points(args)
    inside, part = region.contains(x)
    out = {"certificate": args.certificate, "points": len(x), "x": np.asarray(x).tolist(), "inside": inside.tolist(),
           "part": part}
    emit(args, out, lambda r: [f"{p}: {'inside (' + k + ')' if i else 'outside'}"
                               for p, i, k in zip(r["x"], r["inside"], r["part"])]
                              + [f"{sum(r['inside'])} of {r['points']} points in the certified region"])
    return 0


def add_control(p):
    o.add(p, o.CERTIFICATE, o.POINTS, *o.READS_A_CERTIFICATE[1:], o.JSON)
    p.set_defaults(run=control)


def control(args) -> int:
    import numpy as np

    from ..certificates.control import Controller

    kappa = Controller.load(args.certificate, model=args.model, given=given(args))
    x = points(args)
    u, hold = kappa.plan(x)
    out = {"certificate": args.certificate, "points": len(u), "x": np.asarray(x).tolist(),
           "u": [None if np.isnan(r).any() else r.tolist() for r in u], "hold": hold.tolist()}
    emit(args, out, lambda r: [f"{p}: " + (f"u = {c}" + (f", held {j} steps" if j > 1 else "") if c is not None
                                           else "outside R: no control")
                               for p, c, j in zip(r["x"], r["u"], r["hold"])]
                              + [f"{sum(c is not None for c in r['u'])} of {r['points']} points in R"])
    return 0


def add_check(p):
    o.add(p, *o.READS_A_CERTIFICATE)
    p.add_argument("--depth", type=o.count(0), default=16,
                   help="bisections allowed per leaf or cell, one coordinate at a time (default 16)")
    p.add_argument("--budget", type=o.count(), default=2048, help="sub-boxes allowed per leaf or cell (default 2048)")
    o.WORKERS.add(p, help="re-prove on a local Dask cluster of N workers (1: in this process; default: 2, at most "
                          f"the cores, for a certificate of more than {CHECK_ALONE} leaves and cells, else 1); the "
                          "verdict is the same")
    o.SCHEDULER.add(p, help="re-prove on the Dask cluster at this address")
    o.add(p, o.JSON)
    p.set_defaults(run=check)


CONTROLLED_CELL = 0.1  # a grown cell of a certificate with inputs counts this much of another's work per step held


def check_cluster(args, evidence: dict, controlled: int = 0):
    """Where `check` re-proves: the Dask cluster at --scheduler, a local one of --workers
    (1: this process), and by default a local one of 2 workers (at most the cores) once the
    certificate records more than CHECK_ALONE leaves and cells (`evidence`, its counts, read
    and bounded before any worker starts; the cells of a certificate with inputs, whose
    growth's horizon is `controlled` (0: none), count CONTROLLED_CELL per step, at most 1:
    measured, the 310549 one-step cells of the double integrator took 9.6 s in this process
    and 22.8 s on 2 local workers), else this process."""
    workers = args.workers
    if workers is None and not args.scheduler:
        from ..base.threads import cores

        cells = evidence.get("cells", 0) * (min(1.0, CONTROLLED_CELL * controlled) if controlled else 1)
        work = sum(evidence.get("leaves", {}).values()) + cells
        workers = min(2, len(cores())) if work > CHECK_ALONE else 1
    if workers == 1 and not args.scheduler:
        return None
    from ..search.cluster import Cluster

    args.cluster = Cluster.start(workers, args.scheduler)
    return args.cluster


def check(args) -> int:
    from ..check import CertificateError, NotACertificate, check_certificate, printable, read_certificate

    startup, tied = startup_s(), given(args)
    try:  # read and bounded whole (files, statement, evidence) before a worker starts
        cert = read_certificate(args.certificate, tied, args.model)
        g = cert.claim.growth
        cluster = check_cluster(args, cert.data.get("evidence") or {}, g.steps if cert.statement.inputs and g else 0)
    except CertificateError as exc:
        if isinstance(exc, NotACertificate):
            raise
        cert = cluster = None  # INVALID: check_certificate says why
    report = check_certificate(args.certificate if cert is None else cert, depth=args.depth, budget=args.budget,
                               given=tied, model=args.model, progress=not args.json, cluster=cluster)
    report["times"]["startup_s"] = startup
    report["workers"] = 1 if cluster is None else cluster.workers
    emit(args, report, lambda r: [printable(line) for line in check_lines(r, args.certificate)])
    return 0 if report["valid"] else 1


def check_lines(r: dict, certificate: str) -> list:
    """check's text: the verdict, the statement, each condition, the cells and the obligations."""
    lines = [f"{certificate}: {'VALID' if r['valid'] else 'INVALID'}"
             + (f" ({r['reason']})" if "reason" in r else "")
             + (f" (re-proved on {r['workers']} Dask workers)" if r["workers"] > 1 else "")]
    if "statement" in r:
        lines += ["  the statement, as the certificate records it:"] + [f"    {line}" for line in r["statement"]]
        lines.append(f"  its sha256: {r['statement_sha256']}")
        if r["valid"]:
            lines += textwrap.wrap(f"proved: {r['claim']}", 80, initial_indent="  ", subsequent_indent="    ")
    for k, c in r["conditions"].items():
        where = "proved by a search from X (no leaves recorded)" if c.get("searched") else f"{c['leaves']} leaves"
        lines.append(f"  ({k}) {'ok' if c['ok'] else 'FAILS'}: {where}" + (f"; {c['reason']}" if "reason" in c else ""))
    if "cells" in r:
        c = r["cells"]
        lines.append(f"  grown cells {'ok' if c['ok'] else 'FAIL'}: {c['cells']} cells"
                     + (f"; {c['reason']}" if "reason" in c else ""))
    if r.get("obligations"):
        lines.append("  obligations discharged:")
        lines += [w for ob in r["obligations"]
                  for w in textwrap.wrap(f"{ob['key']}: {ob['by']}", 80, initial_indent="    ",
                                         subsequent_indent="      ")]
    return lines


def add_plot(p):
    o.add(p, o.CERTIFICATE)
    o.OUT.add(p, help="FIG.png or FIG.pdf")
    o.GRID.add(p, type=int, default=301, help="points per axis of the figure's grid (default 301)")
    o.add(p, *o.READS_A_CERTIFICATE[1:])
    p.set_defaults(run=plot)


def plot(args) -> int:
    from ..reports.plots import certificate_figure

    fig = certificate_figure(args.certificate, grid=args.grid, model=args.model, given=given(args))
    fig.savefig(args.out, dpi=150, bbox_inches="tight")
    print(f"wrote {args.out}")
    return 0
