"""What the commands share: the system a command builds from its options, its search budget,
the network and P of a model file, the conditions stated by the levels, the statement a
reviewer ties a certificate to, and `Stopped`. Every function imports the engine when it
runs, never at import.
"""
from __future__ import annotations

import dataclasses
import functools
import json


class Stopped(Exception):
    """A command that failed or was interrupted after doing work, having kept what it did."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def emit(args, out: dict, render) -> None:
    """Print `out` as one JSON object with --json, else the lines `render(out)` makes of it:
    the text and the JSON of a command say the same."""
    print(json.dumps(out) if args.json else "\n".join(render(out)))


def load_system(spec):
    """`safedoa.problem.systems.load_system`, imported by the first command that builds a system."""
    from ..problem.systems import load_system

    return load_system(spec)


def with_lyapunov(system, spec):
    """`safedoa.problem.systems.with_lyapunov`, imported where a command takes --lyapunov."""
    from ..problem.systems import with_lyapunov

    return with_lyapunov(system, spec)


def with_box(system, spec):
    """--box lo1,hi1,lo2,hi2,...: the system with another verification box X."""
    if not spec:
        return system
    try:
        v = [float(t) for t in spec.split(",")]
    except ValueError:
        raise ValueError(f"--box expects numbers lo1,hi1,lo2,hi2,..., got {spec!r}") from None
    if len(v) != 2 * system.n:
        raise ValueError(f"--box needs {2 * system.n} numbers for {system.n} states, got {len(v)}")
    return dataclasses.replace(system, domain=[(v[2 * i], v[2 * i + 1]) for i in range(system.n)])


def load(args):
    """The command's system: SYSTEM, with --box and --disturbance applied. Where every
    disturbance is narrowed to a point, the system at that point (no disturbances left)."""
    system = with_box(load_system(args.system), args.box)
    given = getattr(args, "disturbance", None)
    if given:
        system = system.with_disturbances({name: (lo, hi) for name, lo, hi in given})
        lo, hi = system.Theta
        if (lo == hi).all():
            return system.at(lo)
    return system


def placement(args) -> tuple:
    """(device, cluster) of a command that searches: --device (auto: CUDA if torch sees a CUDA
    device, else the CPU) and a Dask cluster for --workers or --scheduler (kept in
    args.cluster, closed by `main`), else None."""
    device = args.device
    if device == "auto":
        import torch

        device = "cuda" if torch.cuda.is_available() else "cpu"
    if (args.workers is not None or args.scheduler) and getattr(args, "cluster", None) is None:
        from ..search.cluster import Cluster

        args.cluster = Cluster.start(args.workers, args.scheduler, args.pieces)
    return device, getattr(args, "cluster", None)


def budget(args, n: int | None = None):
    """The search budget of a command: --max-boxes per search and the stall rule --stall, by
    default those of a level search on an n-dimensional system (`Budget.for_dimension(n)`; n
    None: `Budget()`'s, for fixed-level proofs), --time-budget seconds as a safety net (none
    by default), where `placement` says."""
    from ..search.verify import Budget

    device, cluster = placement(args)
    changes = {k: v for k, v in (("boxes", args.max_boxes), ("stall", args.stall)) if v is not None}
    make = Budget if n is None else functools.partial(Budget.for_dimension, n)
    return make(time_s=args.time_budget if args.time_budget is not None else float("inf"),
                device=device, cluster=cluster, **changes)


def network_and_P(system, path):
    """The network of a model file and P: the file's own P (the authors' files hold one)
    or the solution of the discrete Lyapunov equation."""
    import numpy as np

    from ..enclosures.network import load_model
    from ..truth.values import lyapunov_matrix

    mlp = load_model(path, system.n)
    with np.load(path, allow_pickle=False) as data:
        P = np.array(data["P"], dtype=float) if "P" in data.files else lyapunov_matrix(system.nominal().A)
    return mlp, P


def form_and_w1(args):
    """--w1 for the paper form; the shell form has none. Without --form, --w1 picks the
    paper form (so commands written before the shell form keep their meaning)."""
    if args.form is None:
        args.form = "paper" if args.w1 is not None else "shell"
    if args.form == "paper" and args.w1 is None:
        raise ValueError("--form paper needs --w1 (the shell form, the default, needs only --c2 and --w2)")
    if args.form == "shell" and args.w1 is not None:
        raise ValueError("--w1 is a level of the paper form: add --form paper, or leave --w1 out")
    return args.w1 if args.form == "paper" else None


def conditions(args, system, mlp, P, crown: bool) -> dict:
    """The conditions that --c2, --w1, --w2, --eps (and --shell-from) state: (a), (b), (c) of
    the paper form or (s) of the shell form, with (L) of a Lyapunov core at --lyapunov-level
    (of --lyapunov, default the system's own candidate)."""
    from ..certificates.certificate import conditions, functions

    conds = conditions(system, functions(system, mlp, P, crown), args.c2, form_and_w1(args), args.w2, args.eps,
                       getattr(args, "shell_from", None))
    if args.lyapunov_level is not None:
        from ..certificates.lyapunov import condition_L, lyapunov_functions

        if args.lyapunov:
            system = with_lyapunov(system, args.lyapunov)
        if system.lyapunov is None:
            raise ValueError(f"--lyapunov-level: {system.name} has no Lyapunov candidate; give one with --lyapunov")
        conds["L"] = condition_L(system, lyapunov_functions(system, system.lyapunov, P), args.c2,
                                 args.lyapunov_level, args.eps)
    return conds


def given(args):
    """The statement a reviewer ties a certificate to, by their own choice: the system of
    --system (its file is loaded) on the certificate's box, or the certificate's own
    statement, with the candidate of --lyapunov; None without either option."""
    from ..check.reader import read_json
    from ..problem.statement import Statement

    if not (args.system or args.lyapunov):
        return None
    cert = read_json(args.certificate)
    recorded = cert.get("statement")
    if args.system:
        system = load_system(args.system)
        box = (recorded or {}).get("box", cert.get("box"))
        if box is not None:
            system = dataclasses.replace(system, domain=[tuple(b) for b in box])
    elif recorded is None:
        raise ValueError(f"{args.certificate} carries no statement: --lyapunov needs --system FILE:NAME beside it")
    else:
        system = Statement.of_json(recorded).system()
    if args.lyapunov:
        system = with_lyapunov(system, args.lyapunov)
    has_L = recorded["lyapunov"] is not None if recorded else "lyapunov" in cert
    return Statement.of(system, lyapunov=(has_L or bool(args.lyapunov)) and system.lyapunov is not None)


def startup_s() -> float | None:
    """Seconds from this process's start to now (a command calls it once it has imported what
    it needs: the interpreter, the imports, the parsing of the command line, torch's threads
    where it uses torch). Linux, from /proc at its 10 ms resolution; None elsewhere."""
    import os

    try:
        with open("/proc/self/stat") as fh:
            ticks = int(fh.read().rsplit(")", 1)[1].split()[19])  # field 22, starttime
        with open("/proc/uptime") as fh:
            up = float(fh.read().split()[0])
        return round(max(0.0, up - ticks / os.sysconf("SC_CLK_TCK")), 3)
    except (OSError, ValueError, IndexError):
        return None
