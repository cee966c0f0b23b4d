"""The `safedoa` command line: one command per stage of the pipeline.

Every command that takes a SYSTEM accepts a registered name (`safedoa systems` lists them)
or a user file `path/to/file.py:NAME` defining a `safedoa.System` under NAME.

`COMMANDS` is the table of commands: each names the module that defines it (`add_NAME`, which
adds its options from `options` and its function) and a one-line summary. Only the module of
the command that runs is imported, and a command imports the engine (torch, sympy, the
verifier) only when it runs, so that --help, `systems` and a refused option answer at once and
`check` never imports torch (tests/test_startup.py holds that; benchmarks/startup.py measures
it). Commands with --json print one JSON object; their text is rendered from the same dict.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import textwrap

from . import options as o
from .common import Stopped

COMMANDS = {
    "systems": ("stages", "list the registered systems"),
    "doa": ("stages", "ground-truth safe DOA on a grid over X, by simulation"),
    "quadratic": ("stages", "the quadratic certificate: P, c1, c2_max, certified c2"),
    "train": ("stages", "train W_N on Zubov's equation (Section IX; with disturbances the robust one)"),
    "evaluate": ("stages", "residual, data error and IoU with the true safe DOA"),
    "verify": ("conditions", "check conditions (a), (b), (c) or (s) at given levels"),
    "levels": ("conditions", "the largest certified levels c2, w1, w2"),
    "sweep": ("sweep", "papermill runs of a notebook over a grid of parameters, on Dask workers"),
    "export": ("conditions", "conditions (a), (b), (c), (s) or the quadratic (q) as SMT2 (dReal) and VNN-LIB + "
                             "ONNX (alpha-beta-CROWN)"),
    "certify": ("certify", "the whole pipeline: train (or load), quadratic, neural levels, growth, JSON (with "
                           "disturbances: every stage for every theta)"),
    "member": ("certificates", "which points lie in a certificate's certified region"),
    "check": ("certificates", "re-validate a certificate independently of the branch and bound; it reads the "
                              "certificate's statement, its leaves and model, and runs no code"),
    "plot": ("certificates", "the paper-style figure of a certificate"),
    "control": ("certificates", "the feedback of a certificate of a system with inputs at given states (null "
                                "outside its certified region)"),
}
NO_TORCH = ("systems", "check")  # commands that never import torch: their --threads is checked, not applied


def build_parser() -> argparse.ArgumentParser:
    """`safedoa [--version] [--threads N] COMMAND ...`, its help listing `COMMANDS`."""
    from .. import __version__

    width = max(map(len, COMMANDS)) + 4
    table = "\n".join(textwrap.fill(summary, 80, initial_indent=f"  {name:{width - 2}s}", subsequent_indent=" " * width)
                      for name, (_, summary) in COMMANDS.items())
    p = argparse.ArgumentParser(prog="safedoa", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=f"commands:\n{table}\n\n`safedoa COMMAND --help` shows a command's options.")
    p.add_argument("--version", action="version", version=f"safedoa {__version__}")
    o.add(p, o.THREADS)
    p.add_argument("command", nargs="?", choices=COMMANDS, metavar="COMMAND", help="one of the commands below")
    p.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return p


def command_parser(name: str) -> argparse.ArgumentParser:
    """The parser of one command, from its module (imported now)."""
    module, summary = COMMANDS[name]
    p = argparse.ArgumentParser(prog=f"safedoa {name}", description=summary)
    getattr(importlib.import_module(f".{module}", __name__), f"add_{name}")(p)
    o.THREADS.add(p, default=argparse.SUPPRESS)  # --threads after the command too
    return p


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command's arguments: the top-level options, then the command's own."""
    parser = build_parser()
    top = parser.parse_args(argv)
    if top.command is None:
        parser.error("a COMMAND is required (safedoa --help lists them)")
    return command_parser(top.command).parse_args(top.args, argparse.Namespace(command=top.command,
                                                                               threads=top.threads))


def main(argv: list[str] | None = None) -> int:
    from ..base.threads import threads, use

    args = parse(argv)
    try:
        threads(args.threads, measure=False) if args.command in NO_TORCH else use(args.threads)
        return args.run(args)
    except (ValueError, FileNotFoundError) as exc:  # InvalidSystem, VerificationError, ModelFileError, ...
        from ..check.reader import printable

        print(printable(f"safedoa {args.command}: error: {exc}"), file=sys.stderr)
        return 2
    except Stopped as exc:
        print(f"safedoa {args.command}: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        print(f"safedoa {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if getattr(args, "cluster", None) is not None:
            args.cluster.close()
